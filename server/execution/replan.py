"""Re-allocation in flight: the sub-mission of the open tasks, and its plan put back in routes.

When a vehicle is lost, or tasks are added or cancelled, the tasks not yet
started (pending, waiting, or the lost vehicle's) go back to the mission's
allocator with the vehicles still flying. A vehicle busy at a task (flying to
it or holding there) keeps it and starts from there; the rest of every route
is replaced by the new plan. Chains keep their order: a target's open tasks
form the same chain in the sub-mission, and the executor still waits for a
predecessor that is done elsewhere. A task no remaining vehicle is capable of
is reported, not planned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from missions.model import Mission, Position, Target
from missions.plan import Plan
from server.execution.progress import MissionProgress

IN_PROGRESS = frozenset({"active", "holding"})
"""Task states a re-plan does not disturb."""
OPEN = frozenset({"pending", "waiting"})
"""Task states a re-plan may give to another vehicle."""


@dataclass
class SubMission:
    """What goes to the allocator, and how its task ids map back to the mission's."""

    mission: Mission
    ids: dict[str, str]
    """Sub-mission task id -> mission task id."""
    undoable: list[str] = field(default_factory=list)
    """Mission task ids no remaining vehicle has the capability for."""


def build(
    mission: Mission,
    progress: MissionProgress,
    open_tasks: list[str],
    starts: dict[int, Position],
) -> SubMission:
    """The sub-mission of ``open_tasks`` for the vehicles in ``starts`` (no ids: nothing to plan).

    ``starts`` maps each candidate vehicle to where its new route begins [m; ENU]:
    the task it is busy with, or where it is. Each vehicle's range is what is
    left of it after the distance flown so far.
    """
    specs = {s.id: s for s in mission.task_specs()}
    vehicles = [
        mission.vehicle(k).model_copy(
            update={
                "position": start,
                "max_range_m": max(
                    1.0, mission.vehicle(k).max_range_m - progress.vehicles[k].distance_m
                ),
            }
        )
        for k, start in sorted(starts.items())
    ]
    offered = {c for v in vehicles for c, level in v.capabilities.items() if level > 0}
    chains: dict[str, list[str]] = {}
    undoable: list[str] = []
    for task_id in sorted(open_tasks, key=lambda t: specs[t].index):
        if specs[task_id].task.needs in offered:
            chains.setdefault(specs[task_id].target_id, []).append(task_id)
        else:
            undoable.append(task_id)
    if not chains or not vehicles:
        return SubMission(mission, {}, undoable + [t for c in chains.values() for t in c])
    targets, ids = [], {}
    for target_id, chain in chains.items():
        targets.append(
            Target(
                id=target_id,
                position=specs[chain[0]].position,
                tasks=[specs[t].task for t in chain],
            )
        )
        ids.update({f"{target_id}/{order}": t for order, t in enumerate(chain)})
    sub = mission.model_copy(update={"vehicles": vehicles, "targets": targets})
    return SubMission(Mission.model_validate(sub.model_dump()), ids, undoable)


def routes(plan: Plan, sub: SubMission) -> tuple[dict[int, list[str]], list[str]]:
    """The plan as mission task ids per vehicle, and the open tasks it left undone."""
    new = {r.vehicle_id: [sub.ids[t.task_id] for t in r.tasks] for r in plan.routes}
    placed = {t for route in new.values() for t in route}
    return new, [t for t in sub.ids.values() if t not in placed]
