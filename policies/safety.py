"""The safety filter: every controller's velocity set-points pass it before they leave.

A braking-aware, latency-aware barrier in the spirit of the safety barrier
certificates of Wang, Ames and Egerstedt (2017): one small quadratic program
per tick keeps every pair's barrier non-negative, and changes a set-point
only when keeping it could bring some pair closer than the separation.

**The barrier.** For a pair (i, j) at centre distance r with unit normal
n = (p_i - p_j) / r and closing speed c = -n . (v_i - v_j), the filter keeps

    h = r - D - c_+ H - (a_i + a_j) H^2 / 2 - c_+^2 / (2 b)  >=  0,
    D = separation + margin,

"room to stop": if the pair keeps closing at c, even speeding up at its full
acceleration, for the dead time H (telemetry age + tick period + command
delay) and then brakes at b (a share of the vehicles' acceleration limits,
WPNAV_ACCEL), it stops short of D. On the
set-points this is one linear constraint per pair (3-D: passing above or
below counts): the commanded closing speed -n . (u_i - u_j) <= B with
B = sqrt(2 b (r - D - c_+ H)), and B < 0 (separate) once a pair is inside
its margin. The program minimises the weighted change to the set-points
subject to every pair's constraint, with a heavily penalised slack so that
it is always feasible; uncontrolled airborne vehicles (taking off, landing)
keep their velocity and the controlled vehicle takes the whole constraint.

**Guarantee.** Suppose (A1) telemetry is at most ``latency_s`` old and a
set-point is held for at most ``tick_s``; (A2) each vehicle's velocity moves
toward its set-point at no less than ``braking_share`` x its acceleration
limit along the pair's normal (the SITL slews at WPNAV_ACCEL; half of it
leaves room for turning), so a pair that shares the change evenly brakes at
b = share x (a_i + a_j) (unevenly: as fast as the busier vehicle allows),
and a vehicle facing an obstacle at share x a_i; (A3) position and
velocity errors stay within ``margin_m``; (A4) uncontrolled vehicles keep
their velocity. Then a pair with h >= 0 at one tick has h >= 0 at the next,
and no pair comes closer than ``separation_m``, as long as no slack is used.
Slack is used only when a pair is already inside its margin (h < 0: a vehicle
handed over late, a ground-station takeover, a gust beyond A2); the filter
then asks for the largest separating speed it can, and counts it
(`FilterStats.slack_ticks`). `tests/policies/test_safety.py` checks the
guarantee on random dense scenes in the training simulation.

**Deadlock.** A symmetric stand-off (head-on on one line, a ring closing on
its centre, two vehicles whose waypoints are closer than D) would brake to a
stop on every side. Two deterministic rules break it: a vehicle whose
set-point the filter must change also gets a sideways component to its
right of each conflicting neighbour (perpendicular to the normal, so it
costs no separation), so head-on pairs pass right side to right side and a
crowd turns into a roundabout; and each vehicle weighs in the program by a
priority drawn from its id, so of two vehicles blocking each other the
lighter gives way more. Two waypoints closer together than D cannot both be
held at once: one vehicle waits near its own until the other has gone
(the pools of 200 quads leave a few such pairs; see benchmarks/controller).

Neighbours come from a KD-tree (scipy's ``cKDTree``) within the braking
horizon; the program is solved by OSQP (sparse, warm-started, widely used
for exactly this: many small QPs per second with a changing constraint
pattern), only when some pair's constraint is violated by the controller's
own set-points.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import osqp
from scipy import sparse
from scipy.spatial import cKDTree

from policies.base import NEAR_MISS_M, Controller, FleetObservation

SLACK_WEIGHT = 1.0e4
"""Cost of one (m/s)^2 of constraint slack against one of set-point change."""
EPS = 1e-3
"""OSQP's absolute and relative tolerance."""
SOLVE_TOL_MPS = 0.02
"""Tightening of every constraint so OSQP's tolerance never lets a pair through [m/s]."""
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
"""Spreads the vehicles' priorities (see `SafetyFilter._priority`)."""
STALL_MPS = 1.0
"""Below this closing speed a pair counts its held command only in part [m/s]."""
MAX_ROUNDS = 4
"""Most programs per tick (constraint generation; see `SafetyFilter.filter`)."""
SEPARATE_S = 0.5
"""A pair inside its margin is asked to leave it within this time [s] (no faster: a harder push
makes the pair swing in and out of the margin from tick to tick)."""
MAX_SEPARATING_MPS = 2.0
"""Largest separating speed asked of a pair already inside its margin [m/s]."""


@dataclass(frozen=True)
class FilterConfig:
    """What the filter assumes of the vehicles and the link (see the module docstring)."""

    separation_m: float = NEAR_MISS_M["quad"]
    """No pair may come closer than this, centre to centre [m] (the near-miss distance)."""
    margin_m: float = 0.5
    """Added to the separation: tracking error, telemetry noise, the vehicle's own size [m]."""
    accel_mps2: float = 2.5
    """Acceleration limit of a vehicle that reports none (WPNAV_ACCEL) [m/s^2]."""
    braking_share: float = 0.5
    """Share of each vehicle's acceleration limit the barrier counts on for braking along
    a pair's normal (the rest is left for turning and tracking error)."""
    tick_s: float = 0.1
    """Control period: how long a set-point is held [s]."""
    latency_s: float = 0.1
    """Bound on telemetry age plus command delay, for vehicles that report no age [s]."""
    response_s: float = 0.35
    """How long a vehicle's velocity takes to follow a set-point change [s]: the autopilot
    ends an acceleration-limited change exponentially (0.25 s, `sitl.autopilot.SLEW_TAPER_S`,
    as ArduCopter's jerk limit does) behind its velocity loop's own lag."""
    vertical_weight: float = 2.0
    """Cost of a change of vertical set-point against a horizontal one (prefer to steer)."""
    max_climb_mps: float = 2.0
    max_descent_mps: float = 1.5
    tie_break: float = 0.5
    """Sideways component added to a filtered vehicle's set-point, as a share of its speed."""
    priority_spread: float = 2.0
    """Vehicles weigh 1 to 1 + this in the program, by id: the lighter gives way more."""

    def __post_init__(self) -> None:
        for label in ("separation_m", "accel_mps2", "braking_share", "tick_s"):
            if not getattr(self, label) > 0.0:
                raise ValueError(f"{label} must be positive, got {getattr(self, label)}")
        for label in ("margin_m", "latency_s", "response_s", "tie_break", "priority_spread"):
            if getattr(self, label) < 0.0:
                raise ValueError(f"{label} must be >= 0, got {getattr(self, label)}")

    @property
    def keep_out_m(self) -> float:
        """D: the distance the barrier keeps [m]."""
        return self.separation_m + self.margin_m

    @classmethod
    def for_airframe(cls, airframe: str, **kwargs: float) -> FilterConfig:
        """Defaults for a named airframe: its near-miss distance and a margin that fits it."""
        if airframe not in NEAR_MISS_M:
            raise ValueError(f"unknown airframe {airframe!r}; known: {sorted(NEAR_MISS_M)}")
        margin = 0.5 if airframe == "quad" else 0.1
        merged: dict[str, float] = {"separation_m": NEAR_MISS_M[airframe], "margin_m": margin}
        merged.update(kwargs)
        return cls(**merged)

    @classmethod
    def for_near_miss(cls, near_miss_m: float, **kwargs: float) -> FilterConfig:
        """Defaults for a near-miss distance: the margin scales with it (1.5 m -> 0.5 m)."""
        merged: dict[str, float] = {"separation_m": near_miss_m, "margin_m": near_miss_m / 3.0}
        merged.update(kwargs)
        return cls(**merged)


@dataclass
class FilterStats:
    """What the filter did, over its life (or since `reset`)."""

    ticks: int = 0
    solves: int = 0
    """Ticks on which some set-point had to change."""
    changed: int = 0
    """Set-points changed, summed over ticks."""
    slack_ticks: int = 0
    """Ticks on which some pair was already inside its margin (the guarantee's exception)."""
    seconds: list[float] = field(default_factory=list)
    """Wall time of each tick [s], for the cost benchmark."""

    def as_dict(self) -> dict[str, float | int]:
        times = np.asarray(self.seconds) if self.seconds else np.zeros(1)
        return {"ticks": self.ticks, "solves": self.solves, "changed": self.changed,
                "slack_ticks": self.slack_ticks,
                "p50_ms": round(float(np.median(times)) * 1e3, 3),
                "p99_ms": round(float(np.percentile(times, 99)) * 1e3, 3)}


@dataclass
class _Pairs:
    """The candidate pairs of one tick: indices, normals and right-hand sides."""

    i: np.ndarray
    j: np.ndarray
    """Second index; >= N means an uncontrolled obstacle."""
    normal: np.ndarray
    bound: np.ndarray
    """B: largest permitted commanded closing speed [m/s] (negative: must separate)."""
    inside: np.ndarray
    """Pairs already inside their margin."""

    def subset(self, keep: np.ndarray) -> _Pairs:
        return _Pairs(self.i[keep], self.j[keep], self.normal[keep], self.bound[keep],
                      self.inside[keep])


class SafetyFilter:
    """Minimally invasive separation filter over any controller's set-points."""

    def __init__(self, config: FilterConfig | None = None, keep_times: bool = False) -> None:
        self.config = config or FilterConfig()
        self.stats = FilterStats()
        self.keep_times = keep_times
        self._last: dict[int, tuple[int, np.ndarray]] = {}
        """Vehicle id -> (tick, the set-point it was sent then)."""

    def reset(self) -> None:
        self.stats = FilterStats()
        self._last = {}

    def filter(self, obs: FleetObservation, setpoints: np.ndarray) -> np.ndarray:
        """(N, 3) set-points [m/s; ENU]: ``setpoints`` where they are safe, changed where not.

        Constraint generation: the program starts with the pairs the controller's own
        set-points violate, and takes in any other candidate pair that its solution
        violates, until none does (each round is one small warm program; two are usual).
        """
        started = time.perf_counter()
        ref = np.nan_to_num(np.asarray(setpoints, dtype=float), nan=0.0, posinf=0.0,
                            neginf=0.0)
        held = self._held_commands(obs)
        out = ref
        weight = self._priority(obs)
        pairs = self._pairs(obs, ref, held, weight)
        if pairs is not None:
            active = self._violated(pairs, ref, obs)
            tie = active.copy()
            rounds = 0
            while active.any() and rounds < MAX_ROUNDS:
                out = self._solve(obs, ref, pairs.subset(active), tie[active], weight)
                rounds += 1
                new = self._violated(pairs, out, obs) & ~active
                if not new.any():
                    break
                active |= new
            if rounds:
                self._count(ref, out, pairs.inside[active].any())
        self._remember(obs, out)
        self.stats.ticks += 1
        if self.keep_times:
            self.stats.seconds.append(time.perf_counter() - started)
        return out

    def _ids(self, obs: FleetObservation) -> list[int]:
        ids = obs.vehicle_ids if obs.vehicle_ids is not None else np.arange(len(obs))
        return [int(k) for k in ids]

    def _held_commands(self, obs: FleetObservation) -> np.ndarray:
        """(N, 3) the velocity each vehicle's autopilot is commanding now: the set-point it
        was sent last tick (it slews toward the next one from there), or its own velocity
        for a vehicle that was not steered last tick."""
        held = np.nan_to_num(np.asarray(obs.velocities, dtype=float)).copy()
        for row, key in enumerate(self._ids(obs)):
            last = self._last.get(key)
            if last is not None and last[0] == self.stats.ticks - 1:
                held[row] = last[1]
        return held

    def _remember(self, obs: FleetObservation, out: np.ndarray) -> None:
        tick = self.stats.ticks
        self._last = {key: (tick, out[row].copy()) for row, key in enumerate(self._ids(obs))}

    def _count(self, ref: np.ndarray, out: np.ndarray, inside: bool) -> None:
        stats = self.stats
        stats.solves += 1
        stats.changed += int((np.linalg.norm(out - ref, axis=1) > 0.0).sum())
        if inside:
            stats.slack_ticks += 1

    def _violated(self, pairs: _Pairs, u: np.ndarray, obs: FleetObservation) -> np.ndarray:
        """Pairs whose commanded closing speed under ``u`` exceeds the barrier's bound."""
        return self._commanded_closing(pairs, u, obs) > pairs.bound + SOLVE_TOL_MPS / 2

    # --- the barrier -------------------------------------------------------------------

    def _pairs(self, obs: FleetObservation, ref: np.ndarray, held: np.ndarray,
               weight: np.ndarray) -> _Pairs | None:
        """Pairs within reach of each other's braking horizon, with their constraints.

        Reach is judged at the fastest each vehicle may fly after the program (its own
        speed, its set-point, or the program's speed bounds), so no solution can bring a
        pair into conflict that is not among the candidates.
        """
        cfg = self.config
        n = len(obs)
        pos, vel = obs.all_positions(), obs.all_velocities()
        total = pos.shape[0]
        if n == 0 or total < 2:
            return None
        known = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
        pos = np.where(known[:, None], pos, 1e9 * np.arange(1, total + 1)[:, None])
        vel = np.where(known[:, None], vel, 0.0)
        accel = self._accel(obs, total)
        dead = self._dead_time(obs, total)
        speed = np.linalg.norm(vel, axis=1)
        vmax = np.asarray(obs.max_speed_mps, dtype=float)
        bounded = np.sqrt(2.0 * vmax**2 + max(cfg.max_climb_mps, cfg.max_descent_mps) ** 2)
        speed[:n] = np.maximum(speed[:n], np.maximum(np.linalg.norm(ref, axis=1), bounded))
        brake = cfg.braking_share * float(accel.min())  # the slowest pair: one that brakes
        top = 2.0 * float(speed.max())
        reach = cfg.keep_out_m + top * float(dead.max()) + top * top / (2.0 * brake) + 0.1
        found = cKDTree(pos).query_pairs(reach, output_type="ndarray")
        if found.size == 0:
            return None
        i, j = found[:, 0], found[:, 1]
        swap = i >= n  # the controlled vehicle first; obstacle-obstacle pairs dropped
        i, j = np.where(swap, j, i), np.where(swap, i, j)
        keep = i < n
        i, j = i[keep], j[keep]
        if i.size == 0:
            return None
        d = pos[i] - pos[j]
        r = np.maximum(np.linalg.norm(d, axis=1), 1e-6)
        normal = d / r[:, None]
        # During the dead time the velocity moves from where it is toward the command the
        # autopilot holds (last tick's set-point): the pair closes at up to the larger. A
        # pair that is hardly closing yet counts the held command in proportion, so that a
        # stand-off does not swing between "approach" and "separate" on its own last answer.
        commanded = np.concatenate([held, vel[n:]])
        now = -np.einsum("ij,ij->i", normal, vel[i] - vel[j])
        held_closing = -np.einsum("ij,ij->i", normal, commanded[i] - commanded[j])
        closing = np.maximum(now, held_closing * np.clip(now / STALL_MPS, 0.0, 1.0))
        obstacle = j >= n
        # Both vehicles brake along the normal, each its share of the change (the lighter in
        # the program the more); the pair brakes as fast as the busier one allows. An
        # obstacle does not brake at all.
        w = np.concatenate([weight, np.full(total - n, np.inf)])
        share_i = w[j] / (w[i] + w[j])
        share_i = np.where(obstacle, 1.0, share_i)
        b = cfg.braking_share * np.where(
            obstacle, accel[i],
            np.minimum(accel[i] / share_i, accel[j] / np.maximum(1.0 - share_i, 1e-9)))
        h_dead = np.maximum(dead[i], dead[j])
        room = r - cfg.keep_out_m - np.maximum(closing, 0.0) * h_dead
        bound = np.where(room >= 0.0, np.sqrt(2.0 * b * np.maximum(room, 0.0)),
                         np.maximum(room / SEPARATE_S, -MAX_SEPARATING_MPS))
        # Pairs that cannot conflict within the horizon even closing at full speed.
        worst = speed[i] + speed[j]
        relevant = worst > bound
        if not relevant.any():
            return None
        return _Pairs(i[relevant], j[relevant], normal[relevant], bound[relevant] - SOLVE_TOL_MPS,
                      (room < 0.0)[relevant])

    def _accel(self, obs: FleetObservation, total: int) -> np.ndarray:
        accel = np.full(total, self.config.accel_mps2)
        given = obs.max_accel_mps2
        if given is not None:
            a = np.asarray(given, dtype=float)
            accel[: len(obs)] = np.where(np.isfinite(a) & (a > 0), a, self.config.accel_mps2)
        return accel

    def _dead_time(self, obs: FleetObservation, total: int) -> np.ndarray:
        cfg = self.config
        dead = np.full(total, cfg.latency_s + cfg.tick_s + cfg.response_s)
        ages = obs.telemetry_age_s
        if ages is not None:
            a = np.asarray(ages, dtype=float)
            dead[: len(obs)] = np.maximum(dead[: len(obs)],
                                          np.nan_to_num(a) + cfg.tick_s + cfg.response_s)
        return dead

    @staticmethod
    def _commanded_closing(pairs: _Pairs, u: np.ndarray, obs: FleetObservation) -> np.ndarray:
        other = np.concatenate([u, obs.obstacle_velocities.reshape(-1, 3)])
        return -np.einsum("ij,ij->i", pairs.normal, u[pairs.i] - other[pairs.j])

    # --- the program -------------------------------------------------------------------

    def _solve(self, obs: FleetObservation, ref: np.ndarray, pairs: _Pairs,
               violated: np.ndarray, weight: np.ndarray) -> np.ndarray:
        """The set-points closest to ``ref`` (weighted) that satisfy every pair's bound;
        ``violated``: the pairs the controller's set-points violate (for the tie-break)."""
        cfg = self.config
        n = len(obs)
        want = ref.copy()
        self._tie_break(want, ref, pairs, violated)
        # Only the vehicles of some candidate pair take part; the rest keep their set-point.
        members = np.unique(np.concatenate([pairs.i, pairs.j[pairs.j < n]]))
        col = np.full(n, -1)
        col[members] = np.arange(members.size)
        k, m = members.size, pairs.i.size
        priority = weight[members]
        weights = (priority[:, None] * np.array([1.0, 1.0, cfg.vertical_weight])).ravel()
        p_diag = np.concatenate([weights, np.full(m, SLACK_WEIGHT)])
        q = np.concatenate([-weights * want[members].ravel(), np.zeros(m)])
        rows, cols, vals = [], [], []
        rhs = pairs.bound.copy()
        both = pairs.j < n
        for axis in range(3):
            rows.append(np.arange(m))
            cols.append(3 * col[pairs.i] + axis)
            vals.append(-pairs.normal[:, axis])
            rows.append(np.arange(m)[both])
            cols.append(3 * col[pairs.j[both]] + axis)
            vals.append(pairs.normal[both, axis])
        obstacles = obs.obstacle_velocities.reshape(-1, 3)
        if (~both).any():
            rhs[~both] -= np.einsum("ij,ij->i", pairs.normal[~both],
                                    obstacles[pairs.j[~both] - n])
        rows.append(np.arange(m))
        cols.append(3 * k + np.arange(m))
        vals.append(-np.ones(m))  # the slack loosens its pair's constraint
        a_pairs = sparse.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(m, 3 * k + m))
        a_bounds = sparse.identity(3 * k + m, format="csc")
        vmax = np.asarray(obs.max_speed_mps, dtype=float)[members]
        lo = np.concatenate([np.column_stack([-vmax, -vmax, np.full(k, -cfg.max_descent_mps)])
                             .ravel(), np.zeros(m)])
        hi = np.concatenate([np.column_stack([vmax, vmax, np.full(k, cfg.max_climb_mps)])
                             .ravel(), np.full(m, np.inf)])
        # A reference outside the bounds (a fast climb) must not make the program infeasible.
        lo = np.minimum(lo, np.concatenate([want[members].ravel(), np.zeros(m)]))
        hi = np.maximum(hi, np.concatenate([want[members].ravel(), np.zeros(m)]))
        solver = osqp.OSQP()
        solver.setup(P=sparse.diags(p_diag, format="csc"), q=q,
                     A=sparse.vstack([a_pairs, a_bounds], format="csc"),
                     l=np.concatenate([np.full(m, -np.inf), lo]),
                     u=np.concatenate([rhs, hi]),
                     verbose=False, polishing=True, eps_abs=EPS, eps_rel=EPS,
                     max_iter=4000)
        x0 = np.concatenate([want[members].ravel(), np.zeros(m)])
        solver.warm_start(x=x0)
        result = solver.solve(raise_error=False)
        x = result.x
        out = ref.copy()
        if x is None or not np.all(np.isfinite(x)):
            out[members] = self._brake_fallback(ref[members])
        else:
            out[members] = x[: 3 * k].reshape(k, 3)
        unchanged = np.linalg.norm(out - ref, axis=1) < 1e-4
        out[unchanged] = ref[unchanged]
        return out

    def _tie_break(self, want: np.ndarray, ref: np.ndarray, pairs: _Pairs,
                   violated: np.ndarray) -> None:
        """Add to each vehicle of a violated pair a sideways component to its right of the
        neighbour (ENU, horizontal, perpendicular to the pair's normal)."""
        if self.config.tie_break <= 0.0:
            return
        n = ref.shape[0]
        side = np.zeros_like(ref)
        for own, sign in ((pairs.i, 1.0), (pairs.j, -1.0)):
            sel = violated & (own < n)
            toward = -sign * pairs.normal[sel, :2]  # own vehicle -> the other one
            norm = np.maximum(np.linalg.norm(toward, axis=1, keepdims=True), 1e-9)
            right = np.column_stack([toward[:, 1], -toward[:, 0]]) / norm
            np.add.at(side[:, :2], own[sel], right)
        norm = np.linalg.norm(side[:, :2], axis=1, keepdims=True)
        speed = np.linalg.norm(ref[:, :2], axis=1, keepdims=True)
        scale = np.where(norm > 1e-9, self.config.tie_break * speed / np.maximum(norm, 1e-9),
                         0.0)
        want[:, :2] += side[:, :2] * scale

    def _priority(self, obs: FleetObservation) -> np.ndarray:
        """(N,) each vehicle's weight in the program: 1 to 1 + ``priority_spread`` by its id,
        spread by the golden ratio so that neighbours rarely weigh the same. The lighter of a
        pair takes the larger share of a change (and the pair brakes as the busier allows):
        two vehicles face to face do not both stop."""
        ids = np.asarray(self._ids(obs), dtype=float)
        return 1.0 + self.config.priority_spread * np.mod(ids * GOLDEN, 1.0)

    @staticmethod
    def _brake_fallback(ref: np.ndarray) -> np.ndarray:
        """No solution: stop (always consistent with a pair outside its margin)."""
        return np.zeros_like(ref)


class FilteredController:
    """Any controller with its set-points passed through a `SafetyFilter`."""

    def __init__(self, controller: Controller, safety: SafetyFilter) -> None:
        self.inner = controller
        self.safety = safety
        self.name = f"{controller.name}+filter"

    def setpoints(self, obs: FleetObservation) -> np.ndarray:
        return self.safety.filter(obs, self.inner.setpoints(obs))

    def reset(self) -> None:
        self.inner.reset()
        self.safety.reset()


def filtered(controller: Controller, near_miss_m: float, **kwargs: float) -> FilteredController:
    """``controller`` behind a filter for the airframe with near-miss distance ``near_miss_m``."""
    return FilteredController(controller, SafetyFilter(FilterConfig.for_near_miss(near_miss_m,
                                                                                  **kwargs)))

