"""Separation between airborne vehicles, as the server sees it: minimum distance and near-misses.

A mission that completes with two vehicles 0.25 m apart has not gone well,
so the executor feeds every telemetry update here and the results report the
closest approach and the count of near-misses (a pair of airborne vehicles
entering the ``near_miss_m`` zone counts once per approach, not per sample).
"""

from __future__ import annotations

import math
from itertools import combinations

Position = tuple[float, float, float]

AIRBORNE_ALT_M = 0.5
"""Vehicles below this altitude are on (or at) the ground and not counted [m]."""


class SeparationMonitor:
    """Closest approach and near-miss events over one mission."""

    def __init__(self, near_miss_m: float) -> None:
        self.near_miss_m = near_miss_m
        self.min_separation_m = math.inf
        self.near_misses = 0
        self._inside: set[tuple[int, int]] = set()

    def update(self, positions: dict[int, Position]) -> None:
        """One sample of the airborne fleet: vehicle id -> position [m; ENU]."""
        airborne = sorted((k, p) for k, p in positions.items() if p[2] >= AIRBORNE_ALT_M)
        inside: set[tuple[int, int]] = set()
        for (a, pa), (b, pb) in combinations(airborne, 2):
            d = math.dist(pa, pb)
            self.min_separation_m = min(self.min_separation_m, d)
            if d < self.near_miss_m:
                inside.add((a, b))
        self.near_misses += len(inside - self._inside)
        self._inside = inside

    def summary(self) -> dict[str, float | int | None]:
        """JSON-friendly figures (no pair ever airborne together: separation None)."""
        sep = None if math.isinf(self.min_separation_m) else round(self.min_separation_m, 3)
        return {
            "min_separation_m": sep,
            "near_misses": self.near_misses,
            "near_miss_m": self.near_miss_m,
        }
