"""What greedy allocators track per vehicle while they hand out tasks."""

from __future__ import annotations

from dataclasses import dataclass, field

from missions.model import Mission, Position, TaskSpec, Vehicle, distance


@dataclass
class VehicleState:
    """A vehicle part-way through being planned: where and when it is free."""

    vehicle: Vehicle
    position: Position
    free_at_s: float = 0.0
    travelled_m: float = 0.0
    used: dict[str, float] = field(default_factory=dict)
    tasks: list[str] = field(default_factory=list)

    def can_take(self, spec: TaskSpec) -> bool:
        """Whether the task matches the vehicle's type and fits its range and resources."""
        task = spec.task
        if self.vehicle.level(task.needs) <= 0:
            return False
        if self.travelled_m + distance(self.position, spec.position) > self.vehicle.max_range_m:
            return False
        if task.resource:
            carried = self.vehicle.resources.get(task.resource, 0.0)
            left = carried - self.used.get(task.resource, 0.0)
            if task.resource_use > left + 1e-9:
                return False
        return True

    def take(self, mission: Mission, spec: TaskSpec, ready_s: float = 0.0) -> float:
        """Append the task; returns when the vehicle is free again [s]."""
        leg = distance(self.position, spec.position)
        start = max(self.free_at_s + leg / self.vehicle.cruise_speed_mps, ready_s)
        self.free_at_s = start + mission.service_s(spec.task)
        self.travelled_m += leg
        self.position = spec.position
        if spec.task.resource:
            name = spec.task.resource
            self.used[name] = self.used.get(name, 0.0) + spec.task.resource_use
        self.tasks.append(spec.id)
        return self.free_at_s


def initial_states(mission: Mission) -> list[VehicleState]:
    """One state per vehicle at its start position (which must be known)."""
    states = []
    for v in mission.vehicles:
        if v.position is None:
            raise ValueError(f"vehicle {v.id} has no start position")
        states.append(VehicleState(vehicle=v, position=v.position))
    return states
