"""The mission model rejects bad input with an error that names the field."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from missions.model import Mission, Target, Task, Vehicle


def _mission_dict() -> dict:
    return {
        "vehicles": [{"id": 1, "position": [0, 0, 0]}],
        "waypoints": [[10, 0, 10], [0, 10, 10]],
    }


def _error_locs(excinfo: pytest.ExceptionInfo[ValidationError]) -> list[tuple]:
    return [tuple(e["loc"]) for e in excinfo.value.errors()]


def test_waypoint_shorthand_expands_to_visit_targets() -> None:
    mission = Mission.model_validate(_mission_dict())
    assert [t.id for t in mission.targets] == ["wp1", "wp2"]
    assert [s.id for s in mission.task_specs()] == ["wp1/0", "wp2/0"]
    assert mission.task_specs()[0].task.kind == "visit"


def test_unknown_field_is_named() -> None:
    data = _mission_dict()
    data["vehicles"][0]["colour"] = "red"
    with pytest.raises(ValidationError) as excinfo:
        Mission.model_validate(data)
    assert ("vehicles", 0, "colour") in _error_locs(excinfo)


def test_negative_speed_is_named() -> None:
    data = _mission_dict()
    data["vehicles"][0]["cruise_speed_mps"] = -1
    with pytest.raises(ValidationError) as excinfo:
        Mission.model_validate(data)
    assert ("vehicles", 0, "cruise_speed_mps") in _error_locs(excinfo)


def test_negative_resource_is_named() -> None:
    with pytest.raises(ValidationError) as excinfo:
        Vehicle(id=1, resources={"ammo": -2})
    assert ("resources", "ammo") in _error_locs(excinfo)


def test_task_no_vehicle_can_do_names_capability_and_target() -> None:
    with pytest.raises(ValidationError) as excinfo:
        Mission(
            vehicles=[Vehicle(id=1, position=(0, 0, 0))],
            targets=[Target(id="T1", position=(1, 1, 1), tasks=[Task(kind="strike")])],
        )
    message = str(excinfo.value)
    assert "'strike'" in message and "'T1'" in message


def test_capability_at_level_zero_does_not_count() -> None:
    with pytest.raises(ValidationError, match="no vehicle has capability 'visit'"):
        Mission(vehicles=[Vehicle(id=1, capabilities={"visit": 0.0})], waypoints=[(1, 1, 1)])


def test_duplicate_vehicle_ids_are_named() -> None:
    data = _mission_dict()
    data["vehicles"].append({"id": 1})
    with pytest.raises(ValidationError) as excinfo:
        Mission.model_validate(data)
    assert ("vehicles",) in _error_locs(excinfo)
    assert "vehicle ids must be unique" in str(excinfo.value)


def test_duplicate_target_ids_are_named() -> None:
    data = _mission_dict()
    data["targets"] = [{"id": "T", "position": [0, 0, 0]}, {"id": "T", "position": [1, 0, 0]}]
    with pytest.raises(ValidationError) as excinfo:
        Mission.model_validate(data)
    assert ("targets",) in _error_locs(excinfo)


def test_waypoint_id_clash_with_target_is_rejected() -> None:
    data = _mission_dict()
    data["targets"] = [{"id": "wp1", "position": [0, 0, 0]}]
    with pytest.raises(ValidationError, match="target ids must be unique"):
        Mission.model_validate(data)


def test_system_id_out_of_range_is_named() -> None:
    with pytest.raises(ValidationError) as excinfo:
        Vehicle(id=300)
    assert ("id",) in _error_locs(excinfo)


def test_task_specs_link_chain_predecessors(chain: Mission) -> None:
    specs = chain.task_specs()
    assert [s.id for s in specs] == ["A/0", "A/1", "B/0", "B/1"]
    assert [s.predecessor for s in specs] == [None, 0, None, 2]
    assert chain.service_s(specs[0].task) == pytest.approx(6.0)
