"""Who waits for whom at a target: only a vehicle working at the same target occupies it."""

from __future__ import annotations

import json
from pathlib import Path

import missions
from missions.allocators import allocate
from missions.model import Mission
from policies import make_controller
from server.execution.executor import Executor
from server.execution.progress import MissionProgress
from server.mavlink.vehicles import VehicleRegistry, VehicleState
from server.settings import Settings

CROSSING = Path(missions.__file__).parent / "examples" / "crossing_6.json"


def _executor(positions: dict[int, tuple[float, float, float]]) -> Executor:
    registry = VehicleRegistry()
    for sysid, pos in positions.items():
        registry.vehicles[sysid] = VehicleState(sysid, ("127.0.0.1", 0), position=pos)
    return Executor(
        Settings(),
        registry,
        None,
        make_controller("guidance"),  # type: ignore[arg-type]
        lambda *_: None,
    )


def _crossing() -> tuple[Mission, MissionProgress]:
    mission = Mission.model_validate(json.loads(CROSSING.read_text()))
    progress = MissionProgress.from_plan(1, mission, allocate(mission, "hungarian"))
    for v in progress.vehicles.values():
        v.phase = "flying"
    return mission, progress


def _task(progress: MissionProgress, vehicle: int):  # noqa: ANN202
    return progress.tasks[progress.vehicles[vehicle].current_task or ""]


def test_vehicles_waiting_beside_each_others_targets_do_not_block_each_other() -> None:
    """Seen under load: vehicle 4 waited 2 m from cross5 and vehicle 5 2 m from cross4,
    each at its own stand-off point, and each took the other for an occupant."""
    mission, progress = _crossing()
    far = {k: (100.0 * k, 100.0, 10.0) for k in (1, 2, 3, 6)}
    ex = _executor({**far, 4: (4.3, 31.9, 10.0), 5: (10.6, 27.8, 10.0)})
    assert _task(progress, 4).target_id == "cross4" and _task(progress, 5).target_id == "cross5"
    _task(progress, 4).status = _task(progress, 5).status = "waiting"
    assert not ex._blocked(mission, progress, progress.vehicles[4], _task(progress, 4))
    assert not ex._blocked(mission, progress, progress.vehicles[5], _task(progress, 5))


def test_a_vehicle_working_at_the_same_target_occupies_it() -> None:
    mission, progress = _crossing()
    far = {k: (100.0 * k, 100.0, 10.0) for k in (2, 3, 4, 5, 6)}
    at_cross5 = (5.0, 30.5, 10.0)
    ex = _executor({**far, 1: at_cross5})
    mine = _task(progress, 5)
    progress.vehicles[1].route = [mine.task_id]  # vehicle 1 now works at cross5 too
    progress.vehicles[1].cursor = 0
    _task(progress, 1).status = "holding"
    assert ex._blocked(mission, progress, progress.vehicles[5], mine)
    _task(progress, 1).status = "waiting"  # a waiting vehicle occupies nothing
    assert not ex._blocked(mission, progress, progress.vehicles[5], mine)
