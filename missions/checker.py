"""Checks a plan against every hard constraint, independently of how it was made.

Constraints (GMP-DRL's five, generalised to data-defined kinds):

1. type matching: the vehicle's level in the task's capability is above zero;
2. every task assigned exactly once, and each target's chain in order in time
   (the schedule enforces order; a task the schedule could not place because of
   a precedence cycle, or whose predecessor is not done, is a violation);
3. each vehicle's route length at most its ``max_range_m``;
4. and 5. each consumable resource used at most the amount the vehicle carries.

Walking a route in order, a task is *done* when it and everything before it on
the route satisfy 3-5, it satisfies 1, it was scheduled, and its chain
predecessor is done. The completion rate is the share of done tasks.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from missions.model import Mission, Position, distance
from missions.plan import Plan


@dataclass(frozen=True)
class Violation:
    """One broken constraint."""

    constraint: str
    task_id: str | None
    vehicle_id: int | None
    detail: str


def check(mission: Mission, plan: Plan) -> tuple[list[Violation], set[str]]:
    """Every violation in ``plan``, and the set of task ids that count as done."""
    specs = {s.id: s for s in mission.task_specs()}
    violations: list[Violation] = []
    counts = Counter(t.task_id for r in plan.routes for t in r.tasks)
    counts.update(plan.unscheduled)
    for task_id in specs:
        if counts[task_id] == 0:
            violations.append(Violation("assigned_once", task_id, None, "task not assigned"))
        elif counts[task_id] > 1:
            violations.append(
                Violation("assigned_once", task_id, None, f"assigned {counts[task_id]} times")
            )
    for task_id in plan.unscheduled:
        violations.append(
            Violation("precedence", task_id, None, "precedence cycle: task cannot start")
        )
    ok: set[str] = set()
    for route in plan.routes:
        violations += _check_route(mission, route.vehicle_id, [t.task_id for t in route.tasks], ok)
    done = _chain_closure(mission, ok, counts)
    return violations, done


def _check_route(mission: Mission, vehicle_id: int, task_ids: list[str], ok: set[str]) -> list[Violation]:
    vehicle = mission.vehicle(vehicle_id)
    specs = {s.id: s for s in mission.task_specs()}
    out: list[Violation] = []
    travelled = 0.0
    used: Counter[str] = Counter()
    here: Position | None = vehicle.position
    healthy = True
    for task_id in task_ids:
        spec = specs[task_id]
        task = spec.task
        travelled += _dist(here, spec.position)
        here = spec.position
        if task.resource:
            used[task.resource] += task.resource_use
        if vehicle.level(task.needs) <= 0:
            out.append(Violation("type_matching", task_id, vehicle_id,
                                 f"vehicle lacks capability {task.needs!r}"))
            continue
        if travelled > vehicle.max_range_m + 1e-6:
            out.append(Violation("max_range", task_id, vehicle_id,
                                 f"route {travelled:.1f} m > max range {vehicle.max_range_m:.1f} m"))
            healthy = False
        if task.resource and used[task.resource] > vehicle.resources.get(task.resource, 0.0) + 1e-9:
            out.append(Violation("resource", task_id, vehicle_id,
                                 f"{task.resource} used {used[task.resource]:g} > "
                                 f"{vehicle.resources.get(task.resource, 0.0):g} carried"))
            healthy = False
        if healthy:
            ok.add(task_id)
    return out


def _dist(a: Position | None, b: Position) -> float:
    return 0.0 if a is None else distance(a, b)


def _chain_closure(mission: Mission, ok: set[str], counts: Counter[str]) -> set[str]:
    done: set[str] = set()
    specs = mission.task_specs()
    for spec in specs:
        pred_done = spec.predecessor is None or specs[spec.predecessor].id in done
        if spec.id in ok and counts[spec.id] == 1 and pred_done:
            done.add(spec.id)
    return done
