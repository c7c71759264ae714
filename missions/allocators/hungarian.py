"""``hungarian``: the thesis's greedy pool assignment by global matching.

Whenever vehicles become free, all free vehicles are matched to the available
tasks (unassigned, predecessor already assigned, and feasible for that
vehicle) minimising the summed flight distance, with scipy's
``linear_sum_assignment``. Matched vehicles are busy until the matched task
ends; the earliest to finish is free next. When vehicles free up one at a time
this is exactly nearest-neighbour.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from missions.allocators import register
from missions.allocators.fleet_state import VehicleState, initial_states
from missions.model import Mission, TaskSpec, distance
from missions.plan import Assignment

_INFEASIBLE = 1e12


@register("hungarian")
def hungarian(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None) -> Assignment:
    """Repeated global matching of free vehicles to available tasks."""
    states = initial_states(mission)
    specs = mission.task_specs()
    typed = {s.vehicle.id: {t.index for t in specs if s.vehicle.level(t.task.needs) > 0}
             for s in states}
    end_s: dict[int, float] = {}
    pending = list(range(len(specs)))
    now = 0.0
    while pending:
        free = [s for s in states if s.free_at_s <= now + 1e-9]
        available = [specs[i] for i in pending
                     if specs[i].predecessor is None or specs[i].predecessor in end_s]
        matched = _match(free, available, typed)
        for state, spec in matched:
            ready = end_s[spec.predecessor] if spec.predecessor is not None else 0.0
            end_s[spec.index] = state.take(mission, spec, ready)
            pending.remove(spec.index)
        later = [s.free_at_s for s in states if s.free_at_s > now + 1e-9]
        if not matched and not later:
            break
        if later and (not matched or not [s for s in states if s.free_at_s <= now + 1e-9]):
            now = min(later)
    return {s.vehicle.id: s.tasks for s in states}


def _match(
    free: list[VehicleState], available: list[TaskSpec], typed: dict[int, set[int]]
) -> list[tuple[VehicleState, TaskSpec]]:
    """One global matching; ``typed`` (per vehicle id the task indices of its type) skips
    the pairs that could never match before the full check (a 600-task mission has
    millions)."""
    if not free or not available:
        return []
    cost = np.full((len(free), len(available)), _INFEASIBLE)
    for i, state in enumerate(free):
        mine = typed[state.vehicle.id]
        for j, spec in enumerate(available):
            if spec.index in mine and state.can_take(spec):
                cost[i, j] = distance(state.position, spec.position)
    return [(free[i], available[j]) for i, j in min_cost_matching(cost)]


def min_cost_matching(cost: np.ndarray) -> list[tuple[int, int]]:
    """Rows matched to columns minimising the summed cost; entries >= 1e12 are forbidden.

    The one global matching step of this allocator, shared with the online
    waypoint pool of the swarm controller (which matches live positions).
    """
    if cost.size == 0:
        return []
    rows, cols = linear_sum_assignment(cost)
    return [(int(i), int(j)) for i, j in zip(rows, cols, strict=True) if cost[i, j] < _INFEASIBLE]
