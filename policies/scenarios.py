"""Scenarios the controllers are trained and judged on: pools, antipodal swaps, dense pools.

A `Scenario` is data only: start points, waypoints, optionally fixed routes
(vehicle i flies ``routes[i]`` in order), the assignment mode and the speed
limit. The same builders feed training, evaluation and tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from policies.pool import LARGE_BOUND, SMALL_BOUND, Bounds, generate_pool


@dataclass(frozen=True)
class Scenario:
    name: str
    starts: np.ndarray
    """(N, 3) start points [m; ENU], airborne."""
    waypoints: np.ndarray
    """(W, 3) waypoints [m; ENU]."""
    bounds: Bounds
    mode: str = "distance"
    routes: list[list[int]] | None = None
    """Fixed per-vehicle waypoint orders (overrides the mode)."""
    max_speed_mps: float = 3.0

    @property
    def n_vehicles(self) -> int:
        return len(self.starts)


def _starts_in(
    n: int, bounds: Bounds, spacing_m: float, rng: np.random.Generator
) -> np.ndarray:
    """``n`` start points in ``bounds`` (altitude mid-volume), ``spacing_m`` apart if possible."""
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    mid = 0.5 * (lo[2] + hi[2])
    flat = ((lo[0], lo[1], mid), (hi[0], hi[1], mid))
    return generate_pool(n, flat, spacing_m, rng)


def pool_scenario(
    n_vehicles: int,
    n_waypoints: int,
    bounds: Bounds = SMALL_BOUND,
    mode: str = "distance",
    seed: int = 0,
    max_speed_mps: float = 3.0,
    spacing_m: float = 1.0,
    min_separation_m: float = 0.6,
) -> Scenario:
    """The thesis's pool: random waypoints and random start points in one volume."""
    rng = np.random.default_rng(seed)
    waypoints = generate_pool(n_waypoints, bounds, min_separation_m, rng)
    starts = _starts_in(n_vehicles, bounds, spacing_m, rng)
    return Scenario(f"pool-{n_vehicles}x{n_waypoints}", starts, waypoints, bounds, mode,
                    None, max_speed_mps)


def antipodal_scenario(
    n_vehicles: int,
    radius_m: float | None = None,
    altitude_m: float = 5.0,
    spacing_m: float = 3.0,
    max_speed_mps: float = 5.0,
    seed: int = 0,
    jitter_m: float = 0.0,
) -> Scenario:
    """N vehicles on a circle, each flying to the opposite point: every path crosses the centre.

    The radius defaults to the larger of 10 m and what puts neighbours on the
    circle ``spacing_m`` apart.
    """
    rng = np.random.default_rng(seed)
    if radius_m is None:
        radius_m = max(10.0, n_vehicles * spacing_m / (2.0 * math.pi))
    phase = float(rng.uniform(0.0, 2.0 * math.pi)) if jitter_m > 0 else 0.0
    angles = phase + 2.0 * math.pi * np.arange(n_vehicles) / n_vehicles
    ring = np.stack([np.cos(angles), np.sin(angles), np.zeros(n_vehicles)], axis=1) * radius_m
    ring[:, 2] = altitude_m
    starts = ring + np.concatenate([rng.normal(0, jitter_m, (n_vehicles, 2)),
                                    np.zeros((n_vehicles, 1))], axis=1)
    goals = ring * np.array([-1.0, -1.0, 1.0])
    r = radius_m + 2.0
    bounds: Bounds = ((-r, -r, altitude_m - 1.0), (r, r, altitude_m + 1.0))
    return Scenario(f"antipodal-{n_vehicles}", starts, goals, bounds, "distance",
                    [[i] for i in range(n_vehicles)], max_speed_mps)


def dense_scenario(seed: int = 0, max_speed_mps: float = 3.0) -> Scenario:
    """6 vehicles and 60 waypoints in the small bound."""
    s = pool_scenario(6, 60, SMALL_BOUND, "distance", seed, max_speed_mps)
    return Scenario("dense-6x60", s.starts, s.waypoints, s.bounds, s.mode, None, max_speed_mps)


def scaled_bounds(bounds: Bounds, scale: float) -> Bounds:
    """``bounds`` stretched horizontally by ``scale`` around the origin (altitudes kept)."""
    (x0, y0, z0), (x1, y1, z1) = bounds
    return ((x0 * scale, y0 * scale, z0), (x1 * scale, y1 * scale, z1))


__all__ = [
    "LARGE_BOUND", "SMALL_BOUND", "Scenario", "antipodal_scenario", "dense_scenario",
    "pool_scenario", "scaled_bounds",
]
