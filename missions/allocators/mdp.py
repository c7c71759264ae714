"""The allocation MDP of the learned allocators (``drl``, ``gmp_drl``).

One decision per task, in chain-level order (every target's first task, then
every second task, ...; by task index within a level), so a task's chain
predecessor has always been decided before it.

* **State**: the current task's attributes and, per vehicle, its attributes,
  remaining range and resources and what taking the task would cost it, as
  the per-vehicle feature rows of :meth:`AllocationEnv.observe`
  (:data:`TASK_FEATURES`, :data:`VEHICLE_FEATURES`).
* **Action**: the index of the vehicle that takes the task. The task goes
  to that vehicle's best slot: of the ``TOP_K`` cheapest range- and
  resource-feasible positions in its route (by the insertion estimate of
  :func:`missions.allocators.insertion.candidates`), the one of highest
  exact utility; when none of those is feasible (a precedence cycle), the
  first feasible one further down the list.
* **Mask**: every action that breaks a hard constraint is removed: type (the
  vehicle lacks the capability), precedence (the chain predecessor is
  undone, or every slot would create a waiting cycle), range (no slot fits
  the vehicle's range) and resources (the use exceeds what is left). The
  mask is exact: an action it admits keeps the plan feasible, and an action
  it removes has no feasible slot (property tests check both against
  :meth:`missions.evaluate.Problem.evaluate` and the checker). A task whose
  mask is empty is left undone with its reason (:data:`REASONS`), and no
  decision is asked for it.
* **Reward** ``R_t = r_base + r_penalty + r_multi`` for the decision on task
  ``j``, with the weights of :mod:`missions.metrics` and ``n`` tasks:

  - ``r_base = (alpha + beta) / n``: the task is done;
  - ``r_penalty = -k / n``: ``k`` tasks that come up next are left undone
    because no vehicle can take them any more (the mask admits no violation,
    so this is the only penalty there can be);
  - ``r_multi = U(after) - U(before)``: the change of the combined utility
    ``U = (gamma / n) sum match - (alpha / L0) distance - (beta / T0) total time``
    (matching, range and time, with the scales ``L0``, ``T0`` of
    :mod:`missions.metrics`).

  So an episode that completes every task has the cumulative reward
  ``U + alpha + beta``: the benchmark's score ``S`` in [0, 1]. Each undone
  task costs ``1 / n``, more than the matching it could save.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from missions.allocators.insertion import candidates
from missions.evaluate import Evaluation, Problem, Routes

TOP_K = 2
"""Slots per vehicle timed exactly when choosing where a task goes."""
VEHICLE_FEATURES = (
    "match", "distance_added_rel", "time_added_rel", "step_reward_rel", "range_left_after",
    "resource_left_after", "use_over_resource_left", "finish_rel", "route_share",
    "can_do_left_share", "slot_share", "feasible",
)
"""Per-vehicle features, scale-free (ratios), in this order."""
TASK_FEATURES = (
    "chain_position", "is_last", "decisions_left", "feasible_share", "demand_over_supply",
    "service_rel",
)
"""Features of the current task, repeated on every vehicle's row."""
N_FEATURES = len(TASK_FEATURES) + 3 * len(VEHICLE_FEATURES)
"""Row width: task features, the vehicle's own, then the mean and max over feasible vehicles."""
REASONS = ("precedence", "out of range", "no resources", "out of range and no resources")
"""Why a task is left undone (the model guarantees a vehicle of the right type)."""


@dataclass
class Observation:
    """What the agent sees before a decision."""

    features: np.ndarray
    """(vehicles, :data:`N_FEATURES`) float32 rows, one per vehicle."""
    mask: np.ndarray
    """(vehicles,) bool: the actions that break no hard constraint."""


Option = tuple[int, Evaluation]
"""Where the task would go in a vehicle's route, and the plan's evaluation then."""


class AllocationEnv:
    """The MDP on one mission (see the module docstring)."""

    def __init__(self, problem: Problem) -> None:
        p = self.p = problem
        self.match = np.asarray(p.match, dtype=np.float64)
        self.order = sorted(range(p.n), key=lambda j: (p.specs[j].order, j))
        self.depth = max(s.order for s in p.specs) + 1
        self.mean_service = max(1e-9, float(np.mean(p.service)))
        self.reset()

    def reset(self) -> None:
        """Every vehicle at its start, no task decided."""
        p = self.p
        self.routes: Routes = [[] for _ in range(p.n_vehicles)]
        empty = p.evaluate(self.routes)
        assert empty is not None
        self.current_eval: Evaluation = empty
        self.undone: dict[int, str] = {}
        self.placed: set[int] = set()
        self._cache: tuple[int, dict[int, Option]] = (-1, {})
        self.cursor = 0
        self._skip()

    @property
    def done(self) -> bool:
        """Whether every task has been decided or left undone."""
        return self.cursor >= len(self.order)

    @property
    def current(self) -> int:
        """Index of the task to decide now."""
        return self.order[self.cursor]

    def options(self, j: int) -> dict[int, Option]:
        """Per admissible vehicle index the slot task ``j`` would take (see the docstring)."""
        p = self.p
        if p.pred[j] >= 0 and p.pred[j] not in self.placed:
            return {}
        slots: dict[int, list[int]] = {}
        for _, i, pos in candidates(p, self.routes, j):
            slots.setdefault(i, []).append(pos)
        out: dict[int, Option] = {}
        for i, positions in slots.items():
            best = self._best_slot(i, j, positions[:TOP_K])
            if best is None:
                best = self._best_slot(i, j, positions[TOP_K:], first=True)
            if best is not None:
                out[i] = best
        return out

    def _best_slot(self, i: int, j: int, positions: list[int], first: bool = False
                   ) -> Option | None:
        best: Option | None = None
        route = self.routes[i]
        for pos in positions:
            route.insert(pos, j)
            e = self.p.evaluate(self.routes)
            del route[pos]
            if e is not None and (best is None or e.utility > best[1].utility):
                best = (pos, e)
                if first:
                    break
        return best

    def current_options(self) -> dict[int, Option]:
        """The admissible vehicles for the current task and their best slots, cached per cursor."""
        if self._cache[0] != self.cursor:
            self._cache = (self.cursor, self.options(self.current))
        return self._cache[1]

    def mask(self) -> np.ndarray:
        """The admissible vehicles for the current task."""
        ok = np.zeros(self.p.n_vehicles, dtype=bool)
        ok[list(self.current_options())] = True
        return ok

    def reason(self, j: int) -> str:
        """Why no vehicle can take task ``j`` now (one of :data:`REASONS`)."""
        p = self.p
        if p.pred[j] >= 0 and p.pred[j] not in self.placed:
            return "precedence"
        name = p.resource[j]
        stocked = [i for i in range(p.n_vehicles) if p.match[i][j] > 0 and (
            name is None or self._used(i, name) + p.use[j] <= p.capacity[i].get(name, 0.0) + 1e-9)]
        typed = [i for i in range(p.n_vehicles) if p.match[i][j] > 0]
        if not stocked:
            if any(self._reaches(i, j) for i in typed):
                return "no resources"
            return "out of range and no resources"
        return "precedence" if any(self._reaches(i, j) for i in stocked) else "out of range"

    def _used(self, i: int, name: str) -> float:
        return sum(self.p.use[k] for k in self.routes[i] if self.p.resource[k] == name)

    def _reaches(self, i: int, j: int) -> bool:
        p, route = self.p, self.routes[i]
        nodes = [p.n + i, *route]
        length = p.route_length(i, route)
        for pos, before in enumerate(nodes):
            after = route[pos] if pos < len(route) else None
            delta = p.dist[before][j] + (p.dist[j][after] - p.dist[before][after]
                                         if after is not None else 0.0)
            if length + delta <= p.max_range[i] + 1e-6:
                return True
        return False

    def _skip(self) -> int:
        """Leave undone every task from the cursor on that no vehicle can take."""
        self._cache = (-1, {})
        skipped = 0
        while not self.done and not self.current_options():
            self.undone[self.current] = self.reason(self.current)
            self.cursor += 1
            skipped += 1
        return skipped

    def observe(self) -> Observation:
        """Feature rows and mask for the current task."""
        p, j, now = self.p, self.current, self.current_eval
        opts = self.current_options()
        v = p.n_vehicles
        mask = self.mask()
        raw = np.zeros((v, 3))
        for i, (_, e) in opts.items():
            raw[i] = (e.distance_m - now.distance_m, e.total_time_s - now.total_time_s,
                      (e.utility - now.utility) * p.n)
        own = np.zeros((v, len(VEHICLE_FEATURES)))
        own[:, 0] = self.match[:, j]
        own[:, 1] = _rel(raw[:, 0], mask)
        own[:, 2] = _rel(raw[:, 1], mask)
        own[:, 3] = raw[:, 2]
        self._fill_vehicle_state(own, j, opts)
        active = own[mask] if mask.any() else own
        pooled = np.concatenate([active.mean(axis=0), active.max(axis=0)])
        pending = self.order[self.cursor:]
        task = np.array([
            p.specs[j].order / max(1, self.depth - 1), float(p.succ[j] < 0),
            len(pending) / p.n, mask.mean(), self._demand_over_supply(j, pending),
            p.service[j] / self.mean_service,
        ])
        rows = np.concatenate([np.broadcast_to(task, (v, task.size)), own,
                               np.broadcast_to(pooled, (v, pooled.size))], axis=1)
        return Observation(rows.astype(np.float32), mask)

    def _fill_vehicle_state(self, own: np.ndarray, j: int, opts: dict[int, Option]) -> None:
        p = self.p
        name = p.resource[j]
        pending = self.order[self.cursor:]
        ends = p.end_times(self.routes) or [0.0] * p.n
        finish = [ends[r[-1]] if r else 0.0 for r in self.routes]
        latest = max(max(finish), 1e-9)
        placed = max(1, len(self.placed))
        own[:, 9] = (self.match[:, pending] > 0).sum(axis=1) / max(1, len(pending))
        for i in range(p.n_vehicles):
            route = self.routes[i]
            length = p.route_length(i, route)
            added = opts[i][1].distance_m - self.current_eval.distance_m if i in opts else 0.0
            own[i, 4] = (p.max_range[i] - length - added) / p.max_range[i]
            if name is not None:
                cap = p.capacity[i].get(name, 0.0)
                left = cap - self._used(i, name)
                own[i, 5] = (left - p.use[j]) / cap if cap > 0 else 0.0
                own[i, 6] = min(2.0, p.use[j] / left) if left > 1e-9 else 2.0
            else:
                own[i, 5], own[i, 6] = 1.0, 0.0
            own[i, 7] = finish[i] / latest
            own[i, 8] = len(route) / placed
            own[i, 10] = opts[i][0] / (len(route) + 1) if i in opts else 0.0
            own[i, 11] = float(i in opts)

    def _demand_over_supply(self, j: int, pending: list[int]) -> float:
        p, name = self.p, self.p.resource[j]
        if name is None:
            return 0.0
        demand = sum(p.use[k] for k in pending if p.resource[k] == name)
        supply = sum(p.capacity[i].get(name, 0.0) - self._used(i, name)
                     for i in range(p.n_vehicles))
        return min(4.0, demand / max(supply, 1e-9))

    def step(self, action: int) -> float:
        """Give the current task to vehicle ``action``; returns ``R_t``."""
        p, j = self.p, self.current
        opts = self.current_options()
        if action not in opts:
            raise ValueError(f"vehicle index {action} is masked for task {p.specs[j].id}")
        pos, e = opts[action]
        self.routes[action].insert(pos, j)
        reward = (p.weights.alpha + p.weights.beta) / p.n + e.utility - self.current_eval.utility
        self.current_eval = e
        self.placed.add(j)
        self.cursor += 1
        return reward - self._skip() / p.n


def _rel(x: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``x`` over its largest magnitude among admissible rows (scale-free)."""
    scale = float(np.max(np.abs(x[mask]))) if mask.any() else 1.0
    return x / max(scale, 1e-9)
