"""Live progress of a mission: per vehicle and per task, in vehicle time.

Everything here is plain data so the API can serve it and the store can save
it as JSON at any moment.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Any

from missions.model import Mission, Position
from missions.plan import Plan
from policies.safety import SafetyFilter
from server.execution.lifecycle import MissionState
from server.execution.separation import SeparationMonitor

TERMINAL_PHASES = frozenset({"idle", "landed", "lost", "failed"})


class TickTimes:
    """Durations of the latest ``size`` control ticks [s, wall], summarised in ms."""

    def __init__(self, size: int = 2000) -> None:
        self.recent: deque[float] = deque(maxlen=size)
        self.count = 0

    def add(self, seconds: float) -> None:
        self.recent.append(seconds)
        self.count += 1

    def summary(self) -> dict[str, float | int | None]:
        """p50, p99 and max over the recent ticks [ms], and how many ticks ran in all."""
        if not self.recent:
            return {"p50": None, "p99": None, "max": None, "ticks": 0}
        ordered = sorted(self.recent)

        def ms(q: float) -> float:
            return round(1000 * ordered[min(len(ordered) - 1, int(q * len(ordered)))], 3)

        return {"p50": ms(0.5), "p99": ms(0.99), "max": ms(1.0), "ticks": self.count}


@dataclass
class TaskProgress:
    """One task's life: pending -> active (vehicle flying to it) -> holding -> done.

    Or ``waiting`` (its predecessor is not done, or the target is occupied),
    ``failed``, ``cancelled`` (by a client, or an abort), ``unassigned`` (no
    vehicle can do it).
    """

    task_id: str
    target_id: str
    kind: str
    vehicle_id: int | None
    position: Position
    service_s: float
    predecessor: str | None
    status: str = "pending"
    reached_s: float | None = None
    done_s: float | None = None


@dataclass
class VehicleProgress:
    """One vehicle's life: preflight -> takeoff -> flying -> returning -> landing -> landed.

    Or ``idle`` (no task), ``lost`` (telemetry stopped), ``failed`` (a command failed),
    ``rejoin`` (a resumed mission's vehicle found in the air, taken back in GUIDED).
    """

    vehicle_id: int
    route: list[str]
    cruise_speed_mps: float
    home: Position
    """Where the vehicle started [m; ENU], where it returns to land."""
    phase: str = "preflight"
    cursor: int = 0
    hold_since_s: float | None = None
    distance_m: float = 0.0
    takeoff_s: float | None = None
    landed_s: float | None = None
    last_position: Position | None = None
    aim: Position | None = None
    """Where to steer instead of the current task (a stand-off point, or home) [m; ENU]."""
    detail: str = ""

    @property
    def current_task(self) -> str | None:
        return self.route[self.cursor] if self.cursor < len(self.route) else None

    def add_track(self, position: Position) -> None:
        """Integrate flown distance from consecutive telemetry positions [m]."""
        if self.last_position is not None and self.phase not in TERMINAL_PHASES:
            self.distance_m += math.dist(self.last_position, position)
        self.last_position = position


@dataclass
class MissionProgress:
    """Everything about a mission in flight."""

    mission_id: int
    vehicles: dict[int, VehicleProgress]
    tasks: dict[str, TaskProgress]
    status: MissionState = MissionState.PLANNED
    start_s: float | None = None
    time_s: float = 0.0
    """Mission time so far [s of vehicle time]."""
    wall_s: float = 0.0
    detail: str = ""
    controller: str | None = None
    """Name of the controller that flies the mission."""
    separation: SeparationMonitor | None = None
    safety_filter: SafetyFilter | None = None
    """The filter the set-points passed (None: off)."""
    ticks: TickTimes = field(default_factory=lambda: TickTimes())
    """Wall time of the latest control ticks (telemetry to setpoints sent)."""
    failsafe: dict[int, dict[str, dict[str, float]]] = field(default_factory=dict)
    """Per vehicle, its failsafe parameters before the server armed its own (to restore)."""

    @classmethod
    def from_plan(cls, mission_id: int, mission: Mission, plan: Plan) -> MissionProgress:
        specs = {s.id: s for s in mission.task_specs()}
        owner = {t.task_id: r.vehicle_id for r in plan.routes for t in r.tasks}
        by_index = list(specs.values())
        tasks = {
            s.id: TaskProgress(
                task_id=s.id,
                target_id=s.target_id,
                kind=s.task.kind,
                vehicle_id=owner.get(s.id),
                position=s.position,
                service_s=mission.service_s(s.task),
                predecessor=by_index[s.predecessor].id if s.predecessor is not None else None,
                status="pending" if s.id in owner else "unassigned",
            )
            for s in specs.values()
        }
        vehicles = {
            r.vehicle_id: VehicleProgress(
                vehicle_id=r.vehicle_id,
                route=[t.task_id for t in r.tasks],
                cruise_speed_mps=mission.vehicle(r.vehicle_id).cruise_speed_mps,
                home=mission.vehicle(r.vehicle_id).position or (0.0, 0.0, 0.0),
                phase="preflight" if r.tasks else "idle",
            )
            for r in plan.routes
        }
        return cls(mission_id=mission_id, vehicles=vehicles, tasks=tasks)

    @property
    def done(self) -> int:
        return sum(t.status == "done" for t in self.tasks.values())

    def finished(self) -> bool:
        return all(v.phase in TERMINAL_PHASES for v in self.vehicles.values())

    def snapshot(self) -> dict[str, Any]:
        """JSON-friendly view (what the API serves and the store saves)."""
        return {
            "status": self.status,
            "time_s": round(self.time_s, 3),
            "wall_s": round(self.wall_s, 3),
            "tasks_done": self.done,
            "tasks_total": len(self.tasks),
            "detail": self.detail,
            "controller": self.controller,
            "tick_ms": self.ticks.summary(),
            **self.separation_summary(),
            "vehicles": {str(k): _public_vehicle(v) for k, v in self.vehicles.items()},
            "tasks": {k: asdict(t) for k, t in self.tasks.items()},
            "failsafe": {str(k): v for k, v in self.failsafe.items()},
        }

    def results(self) -> dict[str, Any]:
        """Per-vehicle results table: tasks done, distance flown, flight time."""
        rows = []
        for v in self.vehicles.values():
            flight = (
                (v.landed_s - v.takeoff_s)
                if v.landed_s is not None and v.takeoff_s is not None
                else None
            )
            rows.append(
                {
                    "vehicle_id": v.vehicle_id,
                    "phase": v.phase,
                    "tasks_done": sum(self.tasks[t].status == "done" for t in v.route),
                    "tasks_assigned": len(v.route),
                    "distance_m": round(v.distance_m, 2),
                    "flight_time_s": round(flight, 2) if flight is not None else None,
                }
            )
        return {
            "vehicles": rows,
            "tasks_done": self.done,
            "tasks_total": len(self.tasks),
            "mission_time_s": round(self.time_s, 2),
            "wall_time_s": round(self.wall_s, 2),
            "controller": self.controller,
            "safety_filter": self.filter_summary(),
            **self.separation_summary(),
        }

    def filter_summary(self) -> dict[str, Any]:
        """Whether the safety filter was on, and how often it changed a set-point."""
        if self.safety_filter is None:
            return {"on": False}
        s = self.safety_filter.stats
        return {"on": True, "ticks": s.ticks, "ticks_changed": s.solves,
                "setpoints_changed": s.changed, "ticks_inside_margin": s.slack_ticks}

    def separation_summary(self) -> dict[str, Any]:
        """Minimum separation and near-misses so far (None before the flight starts)."""
        if self.separation is None:
            return {"min_separation_m": None, "near_misses": None, "near_miss_m": None,
                    "incidents": []}
        return self.separation.summary()


def _public_vehicle(v: VehicleProgress) -> dict[str, Any]:
    return {
        "phase": v.phase,
        "current_task": v.current_task,
        "route": v.route,
        "distance_m": round(v.distance_m, 2),
        "takeoff_s": v.takeoff_s,
        "landed_s": v.landed_s,
        "detail": v.detail,
        "home": v.home,
    }
