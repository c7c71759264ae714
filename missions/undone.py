"""Why a plan leaves tasks undone, so a plan never drops work silently.

For every task the checker does not count as done, in chain order:

* ``precedence``: its chain predecessor is not done;
* ``constraint violated``: the plan assigns it, but breaks a hard constraint
  (the checker's report says which);
* ``out of range`` / ``no resources`` / ``out of range and no resources``:
  no vehicle able to do it could still add it to its planned route: none has
  enough of the resource left, or none can insert it within its range (the
  cheapest insertion into its route is measured);
* ``not planned``: some vehicle could still take it, the allocator did not.
"""

from __future__ import annotations

from missions.checker import check
from missions.model import Mission, Position, Task, distance
from missions.plan import Plan, VehicleRoute

REASONS = ("precedence", "constraint violated", "out of range", "no resources",
           "out of range and no resources", "not planned")


def undone_reasons(mission: Mission, plan: Plan) -> dict[str, str]:
    """Task id -> reason (one of :data:`REASONS`) for every task not done."""
    _, done = check(mission, plan)
    assigned = {t.task_id for r in plan.routes for t in r.tasks} | set(plan.unscheduled)
    routes = {r.vehicle_id: r for r in plan.routes}
    tasks = {s.id: s.task for s in mission.task_specs()}
    out: dict[str, str] = {}
    for spec in mission.task_specs():
        if spec.id in done:
            continue
        pred = f"{spec.target_id}/{spec.order - 1}" if spec.order > 0 else None
        if pred is not None and pred not in done:
            out[spec.id] = "precedence"
        elif spec.id in assigned:
            out[spec.id] = "constraint violated"
        else:
            out[spec.id] = _why_not_added(mission, tasks, spec.task, spec.position, routes)
    return out


def _why_not_added(mission: Mission, tasks: dict[str, Task], task: Task, where: Position,
                   routes: dict[int, VehicleRoute]) -> str:
    stocked = reaching = False
    for vehicle in mission.vehicles:
        if vehicle.level(task.needs) <= 0 or vehicle.position is None:
            continue
        route = routes.get(vehicle.id)
        planned = route.tasks if route is not None else []
        has = True
        if task.resource is not None:
            used = sum(tasks[t.task_id].resource_use for t in planned
                       if t.task_id in tasks and tasks[t.task_id].resource == task.resource)
            has = used + task.resource_use <= vehicle.resources.get(task.resource, 0.0) + 1e-9
        points = [vehicle.position, *(t.position for t in planned)]
        length = sum(distance(a, b) for a, b in zip(points, points[1:], strict=False))
        detour = min(
            distance(points[k], where) + (distance(where, points[k + 1]) - distance(
                points[k], points[k + 1]) if k + 1 < len(points) else 0.0)
            for k in range(len(points)))
        reaches = length + detour <= vehicle.max_range_m + 1e-6
        if has and reaches:
            return "not planned"
        stocked, reaching = stocked or has, reaching or reaches
    if stocked and not reaching:
        return "out of range"
    if reaching and not stocked:
        return "no resources"
    return "out of range and no resources"
