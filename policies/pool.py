"""The thesis's dynamic waypoint pool: AVAILABLE -> CLAIMED -> COMPLETED, with owners.

A shared pool of waypoints is served to a fleet. Free vehicles claim
available waypoints by one of three assignment modes:

* ``distance``: global Hungarian matching of every free vehicle to the
  available waypoints (the `missions` allocator's matching step), re-run
  whenever a vehicle becomes free;
* ``sequential``: waypoints in their fixed order, the next one to whichever
  vehicle is free first;
* ``mtsp``: whole routes from the `missions` allocator of that name, planned
  once from the start positions; each vehicle claims its route in order.

A claim is completed when its owner holds inside ``radius_m`` for
``hold_steps`` control steps. A claim that times out or stagnates (no
progress toward the waypoint for ``stagnation_s``) is released, counted as
a failure of that vehicle, and the waypoint returns to the pool.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from missions.allocators import allocate
from missions.allocators.hungarian import min_cost_matching
from missions.model import Mission, Vehicle

MODES = ("distance", "sequential", "mtsp")
NO_TARGET = -1

Bounds = tuple[tuple[float, float, float], tuple[float, float, float]]
SMALL_BOUND: Bounds = ((-5.0, -5.0, 0.5), (5.0, 5.0, 5.0))
"""The thesis's small flight volume [m; ENU]."""
LARGE_BOUND: Bounds = ((-20.0, -20.0, 0.5), (20.0, 20.0, 10.0))
"""The thesis's large flight volume [m; ENU]."""


class Status(IntEnum):
    AVAILABLE = 0
    CLAIMED = 1
    COMPLETED = 2


def generate_pool(
    n: int, bounds: Bounds, min_separation_m: float, rng: np.random.Generator
) -> np.ndarray:
    """(n, 3) random waypoints inside ``bounds``, at least ``min_separation_m`` apart.

    Where the volume cannot hold ``n`` points that far apart, the separation
    starts from what random packing can reach and shrinks (halving) until
    rejection sampling succeeds, so a dense pool is still spread out as far
    as the space allows.
    """
    lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
    if n < 0 or np.any(hi < lo):
        raise ValueError(f"bad pool request: n={n}, bounds={bounds}")
    extent = hi - lo
    spread = extent[extent > 1e-6]
    if spread.size:
        # Random packing rarely beats ~0.6 of the lattice spacing of the volume (or the
        # area, for a flat bound such as start points at one altitude): start no higher.
        lattice = (float(np.prod(spread)) / max(n, 1)) ** (1.0 / spread.size)
        sep = min(min_separation_m, 0.6 * lattice)
    else:
        sep = 0.0
    while True:
        points = _sample_separated(n, lo, hi, sep, rng)
        if points is not None:
            return points
        sep *= 0.5


def _sample_separated(
    n: int, lo: np.ndarray, hi: np.ndarray, sep: float, rng: np.random.Generator
) -> np.ndarray | None:
    points = np.empty((n, 3))
    count, tries = 0, 0
    while count < n:
        tries += 1
        if tries > 50 * (n + 10):
            return None
        q = rng.uniform(lo, hi)
        if count and sep > 0 and np.min(np.linalg.norm(points[:count] - q, axis=1)) < sep:
            continue
        points[count] = q
        count += 1
    return points


@dataclass(frozen=True)
class PoolConfig:
    radius_m: float = 0.5
    """A waypoint is reached inside this distance [m]."""
    hold_steps: int = 5
    """Control steps to hold inside the radius to complete it."""
    mode: str = "distance"
    claim_timeout_s: float = 60.0
    """A claim older than this is released as failed [s]."""
    stagnation_s: float = 8.0
    """A claim without 0.1 m of progress for this long is released as failed [s]."""


class WaypointPool:
    """Waypoint life cycle and per-vehicle counters for one episode.

    Args:
        waypoints: (W, 3) positions [m; ENU].
        n_vehicles: Fleet size.
        config: Radius, hold, mode, timeouts.
        starts: (N, 3) start positions, needed by ``mtsp`` to plan routes.
        speed_mps: Planning speed for ``mtsp``.
        routes: Fixed per-vehicle waypoint orders; when given they replace the mode.
    """

    def __init__(
        self,
        waypoints: np.ndarray,
        n_vehicles: int,
        config: PoolConfig | None = None,
        starts: np.ndarray | None = None,
        speed_mps: float = 5.0,
        routes: list[list[int]] | None = None,
    ) -> None:
        self.config = config or PoolConfig()
        if self.config.mode not in MODES:
            raise ValueError(f"unknown assignment mode {self.config.mode!r}; choose from {MODES}")
        self.waypoints = np.asarray(waypoints, dtype=float).reshape(-1, 3)
        w, n = len(self.waypoints), n_vehicles
        self.status = np.full(w, Status.AVAILABLE, dtype=np.int8)
        self.owner = np.full(w, NO_TARGET, dtype=int)
        self.target = np.full(n, NO_TARGET, dtype=int)
        """Waypoint index each vehicle has claimed (NO_TARGET: none)."""
        self.assigned = np.zeros(n, dtype=int)
        self.failed = np.zeros(n, dtype=int)
        self.completed = np.zeros(n, dtype=int)
        self.completed_by = np.full(w, NO_TARGET, dtype=int)
        self._hold = np.zeros(n, dtype=int)
        self._claimed_at = np.zeros(n)
        self._best = np.full(n, math.inf)
        self._best_at = np.zeros(n)
        self._routes: list[list[int]] = [[] for _ in range(n)]
        self._fixed = routes is not None
        if routes is not None:
            if len(routes) != n:
                raise ValueError(f"{len(routes)} routes for {n} vehicles")
            self._routes = [list(r) for r in routes]
        elif self.config.mode == "mtsp":
            if starts is None:
                raise ValueError("mtsp mode needs the start positions to plan routes")
            self._routes = plan_mtsp_routes(self.waypoints, np.asarray(starts), speed_mps)

    # --- queries ---------------------------------------------------------------------

    @property
    def n_available(self) -> int:
        return int(np.count_nonzero(self.status == Status.AVAILABLE))

    @property
    def n_completed(self) -> int:
        return int(np.count_nonzero(self.status == Status.COMPLETED))

    @property
    def exhausted(self) -> bool:
        """Every waypoint completed (or, in mtsp mode, no route has anything left)."""
        if self.n_completed == len(self.waypoints):
            return True
        follows_routes = self._fixed or self.config.mode == "mtsp"
        return follows_routes and not np.any(self.target >= 0) and not any(self._routes)

    def has_target(self) -> np.ndarray:
        return self.target >= 0

    def target_positions(self, positions: np.ndarray) -> np.ndarray:
        """(N, 3) each vehicle's waypoint, or its own position when it has none."""
        out = np.array(positions, dtype=float, copy=True)
        mask = self.target >= 0
        out[mask] = self.waypoints[self.target[mask]]
        return out

    # --- life cycle ------------------------------------------------------------------

    def assign(self, positions: np.ndarray, now_s: float) -> list[int]:
        """Give free vehicles waypoints by the pool's mode; returns the vehicles that got one."""
        free = [i for i in range(len(self.target)) if self.target[i] < 0]
        if not free:
            return []
        mode = "routes" if self._fixed else self.config.mode
        if mode == "distance":
            pairs = self._match_distance(free, positions)
        elif mode == "sequential":
            pairs = self._match_sequential(free)
        else:
            pairs = self._match_routes(free)
        for vehicle, wp in pairs:
            self._claim(vehicle, wp, positions, now_s)
        return [v for v, _ in pairs]

    def _match_distance(self, free: list[int], positions: np.ndarray) -> list[tuple[int, int]]:
        avail = np.flatnonzero(self.status == Status.AVAILABLE)
        if avail.size == 0:
            return []
        cost = np.linalg.norm(positions[free][:, None, :] - self.waypoints[avail][None], axis=2)
        return [(free[i], int(avail[j])) for i, j in min_cost_matching(cost)]

    def _match_sequential(self, free: list[int]) -> list[tuple[int, int]]:
        avail = np.flatnonzero(self.status == Status.AVAILABLE)
        return [(v, int(wp)) for v, wp in zip(free, avail, strict=False)]

    def _match_routes(self, free: list[int]) -> list[tuple[int, int]]:
        pairs = []
        for v in free:
            route = self._routes[v]
            while route and self.status[route[0]] != Status.AVAILABLE:
                route.pop(0)
            if route:
                pairs.append((v, route.pop(0)))
        return pairs

    def _claim(self, vehicle: int, wp: int, positions: np.ndarray, now_s: float) -> None:
        self.status[wp] = Status.CLAIMED
        self.owner[wp] = vehicle
        self.target[vehicle] = wp
        self.assigned[vehicle] += 1
        self._hold[vehicle] = 0
        self._claimed_at[vehicle] = now_s
        self._best[vehicle] = float(np.linalg.norm(positions[vehicle] - self.waypoints[wp]))
        self._best_at[vehicle] = now_s

    def update(self, positions: np.ndarray, now_s: float) -> tuple[list[int], list[int]]:
        """One control step of holds, completions and releases.

        Returns:
            (vehicles that completed their waypoint, vehicles whose claim failed).
        """
        done, failed = [], []
        cfg = self.config
        for v in map(int, np.flatnonzero(self.target >= 0)):
            wp = int(self.target[v])
            d = float(np.linalg.norm(positions[v] - self.waypoints[wp]))
            if d <= cfg.radius_m:
                self._hold[v] += 1
                if self._hold[v] >= cfg.hold_steps:
                    self._finish(v, wp, Status.COMPLETED)
                    self.completed[v] += 1
                    self.completed_by[wp] = v
                    done.append(v)
                continue
            self._hold[v] = 0
            if d < self._best[v] - 0.1:
                self._best[v], self._best_at[v] = d, now_s
            timed_out = now_s - self._claimed_at[v] > cfg.claim_timeout_s
            stagnant = now_s - self._best_at[v] > cfg.stagnation_s
            if timed_out or stagnant:
                self._finish(v, wp, Status.AVAILABLE)
                self.failed[v] += 1
                failed.append(v)
                if self._fixed or cfg.mode == "mtsp":
                    self._routes[v].insert(0, wp)  # back into its route, to be tried again
        return done, failed

    def _finish(self, vehicle: int, wp: int, status: Status) -> None:
        self.status[wp] = status
        self.owner[wp] = vehicle if status == Status.COMPLETED else NO_TARGET
        self.target[vehicle] = NO_TARGET
        self._hold[vehicle] = 0


def plan_mtsp_routes(
    waypoints: np.ndarray, starts: np.ndarray, speed_mps: float, time_limit_s: float = 1.0
) -> list[list[int]]:
    """Per-vehicle waypoint orders from the `missions` ``mtsp`` allocator."""
    if len(waypoints) == 0:
        return [[] for _ in range(len(starts))]
    mission = Mission(
        name="pool",
        vehicles=[
            Vehicle(id=i + 1, cruise_speed_mps=speed_mps, max_range_m=1e6,
                    position=tuple(float(c) for c in starts[i]))  # type: ignore[arg-type]
            for i in range(len(starts))
        ],
        waypoints=[tuple(float(c) for c in w) for w in waypoints],  # type: ignore[misc]
    )
    plan = allocate(mission, "mtsp", seed=0, time_limit_s=time_limit_s)
    routes: list[list[int]] = [[] for _ in range(len(starts))]
    for route in plan.routes:
        routes[route.vehicle_id - 1] = [int(t.target_id[2:]) - 1 for t in route.tasks]
    return routes
