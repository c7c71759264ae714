"""What a mission is, and how its tasks are assigned to vehicles.

This package imports nothing else of swarmlink: the server, the controller and
the benchmark all build on it.
"""

from missions.model import Mission, Target, Task, Vehicle
from missions.plan import Plan, PlannedTask, VehicleRoute

__all__ = ["Mission", "Plan", "PlannedTask", "Target", "Task", "Vehicle", "VehicleRoute"]
