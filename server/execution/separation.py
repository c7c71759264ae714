"""Separation between airborne vehicles, as the server sees it: closest approach and incidents.

A mission that completes with two vehicles 0.25 m apart has not gone well,
so the executor feeds every telemetry update here. A pair of airborne
vehicles entering the ``near_miss_m`` zone is one near-miss *incident* (once
per approach, not per sample): when it began, which pair, how close they
came while inside, and what each vehicle was doing. The incidents are part
of the mission's results, each is an event of its own, and `swarmlink up`
fails when there are any.

Neighbours come from a KD-tree, so a sample of 200 vehicles costs a
fraction of a millisecond rather than 20 000 pair distances in Python.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import cKDTree

Position = tuple[float, float, float]

AIRBORNE_ALT_M = 0.5
"""Vehicles below this altitude are on (or at) the ground and not counted [m]."""
MAX_INCIDENTS_KEPT = 1000
"""Incidents kept in full per mission; beyond, only counted (a runaway stays readable)."""


@dataclass
class Incident:
    """One near-miss: a pair of airborne vehicles inside the near-miss distance."""

    time_s: float
    """Mission time when the pair entered the zone [s, vehicle time]."""
    vehicles: tuple[int, int]
    distance_m: float
    """Closest centre-to-centre distance while inside [m]."""
    phases: tuple[str, str]
    """Each vehicle's phase when it began (flying, takeoff, landing, ...)."""
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Midpoint of the pair at its closest [m; ENU], for the map."""

    def as_dict(self) -> dict[str, object]:
        out = asdict(self)
        out["distance_m"] = round(self.distance_m, 3)
        out["time_s"] = round(self.time_s, 2)
        out["vehicles"] = list(self.vehicles)
        out["phases"] = list(self.phases)
        out["position"] = [round(c, 2) for c in self.position]
        return out


class SeparationMonitor:
    """Closest approach and near-miss incidents over one mission."""

    def __init__(self, near_miss_m: float) -> None:
        self.near_miss_m = near_miss_m
        self.min_separation_m = math.inf
        self.near_misses = 0
        self.incidents: list[Incident] = []
        self._open: dict[tuple[int, int], Incident | None] = {}
        """Pairs inside the zone now -> their incident (None once past the kept ones)."""

    def update(self, positions: dict[int, Position], time_s: float = 0.0,
               phases: dict[int, str] | None = None) -> list[Incident]:
        """One sample of the fleet: vehicle id -> position [m; ENU]; returns new incidents."""
        airborne = sorted((k, p) for k, p in positions.items() if p[2] >= AIRBORNE_ALT_M)
        seen = {k for k, _ in airborne}
        if len(airborne) < 2:
            self._close(inside={}, seen=seen)
            return []
        ids = np.array([k for k, _ in airborne])
        pts = np.array([p for _, p in airborne], dtype=float)
        tree = cKDTree(pts)
        nearest, _ = tree.query(pts, k=2)
        self.min_separation_m = min(self.min_separation_m, float(nearest[:, 1].min()))
        close = tree.query_pairs(self.near_miss_m, output_type="ndarray")
        inside: dict[tuple[int, int], tuple[float, tuple[float, float, float]]] = {}
        for a, b in close:
            d = float(np.linalg.norm(pts[a] - pts[b]))
            mid = (pts[a] + pts[b]) / 2.0
            inside[(int(ids[a]), int(ids[b]))] = (d, (float(mid[0]), float(mid[1]),
                                                      float(mid[2])))
        fresh: list[Incident] = []
        phases = phases or {}
        for pair, (d, mid) in inside.items():
            if pair in self._open:
                incident = self._open[pair]
                if incident is not None and d < incident.distance_m:
                    incident.distance_m, incident.position = d, mid
                continue
            self.near_misses += 1
            incident = Incident(time_s, pair, d, (phases.get(pair[0], "?"),
                                                  phases.get(pair[1], "?")), mid)
            if len(self.incidents) < MAX_INCIDENTS_KEPT:
                self.incidents.append(incident)
                self._open[pair] = incident
            else:
                self._open[pair] = None
            fresh.append(incident)
        self._close(inside, seen)
        return fresh

    def _close(self, inside: dict[tuple[int, int], object], seen: set[int]) -> None:
        """End the approaches of pairs seen apart; a pair with a vehicle missing from this
        sample (telemetry too old to judge) stays as it was."""
        for pair in list(self._open):
            if pair not in inside and pair[0] in seen and pair[1] in seen:
                del self._open[pair]

    def summary(self) -> dict[str, object]:
        """JSON-friendly figures (no pair ever airborne together: separation None)."""
        sep = None if math.isinf(self.min_separation_m) else round(self.min_separation_m, 3)
        return {
            "min_separation_m": sep,
            "near_misses": self.near_misses,
            "near_miss_m": self.near_miss_m,
            "incidents": [i.as_dict() for i in self.incidents],
        }
