"""Plans: per vehicle an ordered task list with scheduled times.

Every allocator produces an *assignment* (vehicle id -> ordered task ids);
:func:`schedule` turns it into timed routes. Timing rules, used everywhere:

* a vehicle flies straight from its start position through its tasks at its
  cruise speed; route length and flight time include no return leg;
* a task starts when its vehicle has arrived *and* the previous task of the
  same target has ended (the wait counts towards the vehicle's time);
* a task ends ``mission.service_s(task)`` after it starts.

Assignments whose precedence waits form a cycle (vehicle A waits on B while B
waits on A) cannot be scheduled: the tasks caught in the cycle, and everything
after them on the same vehicle, are reported in ``Plan.unscheduled``.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from missions.model import Mission, Position, TaskSpec, distance

Assignment = dict[int, list[str]]
"""Vehicle system id -> ordered list of task ids."""


class PlannedTask(BaseModel):
    """One task in a vehicle's route, with its schedule [s from mission start]."""

    model_config = ConfigDict(frozen=True)

    task_id: str
    target_id: str
    kind: str
    position: Position
    arrive_s: float
    start_s: float
    end_s: float


class VehicleRoute(BaseModel):
    """The ordered tasks of one vehicle."""

    vehicle_id: int
    tasks: list[PlannedTask] = Field(default_factory=list)
    distance_m: float = 0.0
    finish_s: float = 0.0


class Plan(BaseModel):
    """The output of every allocator."""

    method: str
    routes: list[VehicleRoute]
    unassigned: list[str] = Field(default_factory=list)
    unscheduled: list[str] = Field(default_factory=list)
    undone: dict[str, str] = Field(
        default_factory=dict,
        description="Task id -> why it is not done (see missions.undone); empty when all are.",
    )
    wall_time_s: float = 0.0
    metrics: dict[str, float | bool] = Field(default_factory=dict)
    info: dict[str, float | int | str | bool] = Field(
        default_factory=dict,
        description="What the allocator reports about itself (e.g. a solver's bound, status).",
    )

    def assignment(self) -> Assignment:
        """Vehicle id -> ordered task ids, as the allocator chose them."""
        return {r.vehicle_id: [t.task_id for t in r.tasks] for r in self.routes}

    def route(self, vehicle_id: int) -> VehicleRoute:
        """The route of one vehicle (empty when it got no task)."""
        for r in self.routes:
            if r.vehicle_id == vehicle_id:
                return r
        return VehicleRoute(vehicle_id=vehicle_id)


def _start(mission: Mission, vehicle_id: int) -> Position:
    position = mission.vehicle(vehicle_id).position
    if position is None:
        raise ValueError(f"vehicle {vehicle_id} has no start position to plan from")
    return position


def schedule(mission: Mission, assignment: Assignment, method: str) -> Plan:
    """Time an assignment, respecting precedence waits (see module docstring)."""
    specs = {s.id: s for s in mission.task_specs()}
    unknown = [t for ids in assignment.values() for t in ids if t not in specs]
    if unknown:
        raise ValueError(f"unknown task ids in assignment: {unknown}")
    end: dict[int, float] = {}
    cursor = {v: 0 for v in assignment}
    clock = {v: 0.0 for v in assignment}
    where = {v: _start(mission, v) for v in assignment}
    routes = {v: VehicleRoute(vehicle_id=v) for v in assignment}
    progressed = True
    while progressed:
        progressed = False
        for v, ids in assignment.items():
            while cursor[v] < len(ids):
                spec = specs[ids[cursor[v]]]
                if spec.predecessor is not None and spec.predecessor not in end:
                    break
                _advance(mission, routes[v], spec, end, clock, where, v)
                cursor[v] += 1
                progressed = True
    unscheduled = [t for v, ids in assignment.items() for t in ids[cursor[v]:]]
    assigned = {t for ids in assignment.values() for t in ids}
    return Plan(
        method=method,
        routes=[routes[v.id] if v.id in routes else VehicleRoute(vehicle_id=v.id)
                for v in mission.vehicles],
        unassigned=[s for s in specs if s not in assigned],
        unscheduled=unscheduled,
    )


def _advance(
    mission: Mission,
    route: VehicleRoute,
    spec: TaskSpec,
    end: dict[int, float],
    clock: dict[int, float],
    where: dict[int, Position],
    v: int,
) -> None:
    vehicle = mission.vehicle(v)
    leg = distance(where[v], spec.position)
    arrive = clock[v] + leg / vehicle.cruise_speed_mps
    ready = end[spec.predecessor] if spec.predecessor is not None else -math.inf
    start = max(arrive, ready)
    finish = start + mission.service_s(spec.task)
    end[spec.index] = finish
    clock[v] = finish
    where[v] = spec.position
    route.distance_m += leg
    route.finish_s = finish
    route.tasks.append(
        PlannedTask(
            task_id=spec.id, target_id=spec.target_id, kind=spec.task.kind,
            position=spec.position, arrive_s=arrive, start_s=start, end_s=finish,
        )
    )
