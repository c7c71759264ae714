"""Checks a plan against every hard constraint, independently of how it was made.

The checker recomputes distances and times from the mission itself; it trusts
nothing a plan reports except the order of tasks on each route and the times,
which it verifies. Constraints (GMP-DRL's five, generalised to data-defined
kinds):

1. ``type_matching``: the vehicle's level in the task's capability is above zero;
2. ``assigned_once`` / ``precedence`` / ``timing``: no task is assigned twice,
   a task's chain predecessor is assigned too, and in time: a task starts no
   earlier than its vehicle can arrive (previous end + leg / speed) and no
   earlier than its predecessor's end, and lasts at least its service time
   (hold + duration). Tasks the schedule could not place (a precedence cycle)
   are ``precedence`` violations;
3. ``max_range``: each vehicle's route length at most its ``max_range_m``;
4. and 5. ``resource``: each consumable used at most the amount carried.

An *unassigned* task is reported (``unassigned``) but is not a broken
constraint: a plan may leave out what cannot be done, and pays for it in the
completion rate. Walking a route in order, a task is *done* when it and
everything before it on the route satisfy 1 and 3-5, its timing holds, and its
chain predecessor is done. The completion rate is the share of done tasks.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from dataclasses import dataclass

from missions.model import Mission, Position, TaskSpec, distance
from missions.plan import Plan, VehicleRoute

TOLERANCE = 1e-6
"""Slack for floating-point comparisons [m, s or resource units]."""

UNASSIGNED = "unassigned"
"""The one violation kind that does not break a hard constraint."""


@dataclass(frozen=True)
class Violation:
    """One broken constraint (or one unassigned task)."""

    constraint: str
    task_id: str | None
    vehicle_id: int | None
    detail: str


def check(mission: Mission, plan: Plan) -> tuple[list[Violation], set[str]]:
    """Every violation in ``plan``, and the set of task ids that count as done."""
    specs = {s.id: s for s in mission.task_specs()}
    vehicles = {v.id for v in mission.vehicles}
    violations = _structure(plan, specs, vehicles)
    counts = Counter(t.task_id for r in plan.routes for t in r.tasks if t.task_id in specs)
    counts.update(t for t in plan.unscheduled if t in specs)
    ends = {t.task_id: t.end_s for r in plan.routes for t in r.tasks}
    ok: set[str] = set()
    for route in plan.routes:
        if route.vehicle_id in vehicles:
            violations += _check_route(mission, route, specs, ends, ok)
    done = _chain_closure(mission, ok, counts)
    return violations, done


def hard_violations(violations: list[Violation]) -> list[Violation]:
    """The violations that break a hard constraint (all but ``unassigned``)."""
    return [v for v in violations if v.constraint != UNASSIGNED]


def _structure(plan: Plan, specs: dict[str, TaskSpec], vehicles: set[int]) -> list[Violation]:
    out = [Violation("unknown_vehicle", None, r.vehicle_id, "vehicle not in mission")
           for r in plan.routes if r.vehicle_id not in vehicles]
    listed = [t.task_id for r in plan.routes for t in r.tasks] + list(plan.unscheduled)
    out += [Violation("unknown_task", t, None, "task not in mission") for t in listed
            if t not in specs]
    counts = Counter(listed)
    for task_id, spec in specs.items():
        if counts[task_id] == 0:
            out.append(Violation(UNASSIGNED, task_id, None, "task not assigned"))
        elif counts[task_id] > 1:
            out.append(Violation("assigned_once", task_id, None,
                                 f"assigned {counts[task_id]} times"))
        pred = spec.predecessor
        if counts[task_id] and pred is not None:
            pred_id = _id_at(specs, pred)
            if counts[pred_id] == 0:
                out.append(Violation("precedence", task_id, None,
                                     f"predecessor {pred_id} is not assigned"))
    out += [Violation("precedence", t, None, "precedence cycle: task cannot start")
            for t in plan.unscheduled if t in specs]
    return out


def _id_at(specs: dict[str, TaskSpec], index: int) -> str:
    return next(s.id for s in specs.values() if s.index == index)


def _check_route(
    mission: Mission,
    route: VehicleRoute,
    specs: dict[str, TaskSpec],
    ends: dict[str, float],
    ok: set[str],
) -> list[Violation]:
    vehicle = mission.vehicle(route.vehicle_id)
    by_index = {s.index: s.id for s in specs.values()}
    out: list[Violation] = []
    travelled, free_at = 0.0, 0.0
    used: defaultdict[str, float] = defaultdict(float)
    here: Position | None = vehicle.position
    healthy = True
    for planned in route.tasks:
        spec = specs.get(planned.task_id)
        if spec is None:
            healthy = False
            continue
        task, vid = spec.task, route.vehicle_id
        leg = _dist(here, spec.position)
        travelled += leg
        here = spec.position
        if task.resource:
            used[task.resource] += task.resource_use
        problems: list[Violation] = []
        if vehicle.level(task.needs) <= 0:
            problems.append(Violation("type_matching", spec.id, vid,
                                      f"vehicle lacks capability {task.needs!r}"))
        if travelled > vehicle.max_range_m + TOLERANCE:
            problems.append(Violation("max_range", spec.id, vid,
                                      f"route {travelled:.1f} m > max range "
                                      f"{vehicle.max_range_m:.1f} m"))
        carried = vehicle.resources.get(task.resource, 0.0) if task.resource else 0.0
        if task.resource and used[task.resource] > carried + TOLERANCE:
            problems.append(Violation("resource", spec.id, vid,
                                      f"{task.resource} used {used[task.resource]:g} > "
                                      f"{carried:g} carried"))
        pred_end = ends.get(by_index[spec.predecessor]) if spec.predecessor is not None else None
        earliest = free_at + leg / vehicle.cruise_speed_mps
        problems += _timing(mission, spec, vid, planned.start_s, planned.end_s, earliest,
                            pred_end)
        free_at = planned.end_s
        out += problems
        healthy = healthy and not problems
        if healthy:
            ok.add(spec.id)
    return out


def _timing(
    mission: Mission, spec: TaskSpec, vid: int, start: float, end: float,
    earliest: float, pred_end: float | None,
) -> list[Violation]:
    out = []
    if start < earliest - TOLERANCE:
        out.append(Violation("timing", spec.id, vid,
                             f"starts at {start:.2f} s, cannot arrive before {earliest:.2f} s"))
    if pred_end is not None and start < pred_end - TOLERANCE:
        out.append(Violation("precedence", spec.id, vid,
                             f"starts at {start:.2f} s before its predecessor ends "
                             f"at {pred_end:.2f} s"))
    if end - start < mission.service_s(spec.task) - TOLERANCE:
        out.append(Violation("timing", spec.id, vid,
                             f"lasts {end - start:.2f} s < service "
                             f"{mission.service_s(spec.task):.2f} s"))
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
