"""The ground-station failsafe the server arms before flying, and an interrupted mission resumed.

Fake vehicles answer PARAM_REQUEST_READ / PARAM_SET like ArduCopter; the fake's
clock runs 10x the wall clock, so the timeout written is 10x the setting.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.settings import Settings
from tests.server.conftest import open_client, wait_until
from tests.server.fake_vehicle import FakeVehicle
from tests.server.test_executor_faults import _finish
from tests.server.test_missions_api import _connected, _mission

OWN = {"SYSID_MYGCS": 255.0, "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0}


def _events(client: TestClient, mission_id: int) -> list[dict]:
    text = client.get(f"/api/v1/missions/{mission_id}/events").text
    return [json.loads(x[6:]) for x in text.splitlines() if x.startswith("data: ")]


def test_failsafe_armed_before_flight_and_restored_after(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 201
    mission_id = reply.json()["id"]
    assert _finish(client, mission_id)["status"] == "completed"
    for v in vehicles:
        sets = dict(v.param_sets[:3])
        assert sets["SYSID_MYGCS"] == 250.0 and sets["FS_GCS_ENABLE"] == 1.0, v.param_sets
        assert 20.0 <= sets["FS_GCS_TIMEOUT"] <= 40.0, "3 s wall on a clock 10x as fast"
        assert v.params == OWN, "restored on release"
    kinds = [e["kind"] for e in _events(client, mission_id)]
    assert kinds.count("failsafe_set") == 2 and kinds.count("failsafe_restored") == 2
    assert kinds.index("failsafe_set") < kinds.index("takeoff")


UPDATED = re.compile(r"FS_GCS_TIMEOUT ([\d.]+) -> ([\d.]+) s \(clock ([\d.]+)x -> ([\d.]+)x\)")


def _timeouts(vehicle: FakeVehicle) -> list[float]:
    return [value for name, value in vehicle.param_sets if name == "FS_GCS_TIMEOUT"]


def test_failsafe_timeout_follows_a_clock_that_speeds_up_mid_mission(
    client: TestClient, fleet
) -> None:
    """Armed at 3x (about 9 s), then the clocks run at 12x: rewritten to 2x that or more
    (a starved fake may fall short of 12x), and the vehicle's own 5 s restored at the end."""
    vehicles = fleet(2)
    for v in vehicles:
        v.time_scale = 3.0
    _connected(client, 2)
    reply = client.post("/api/v1/missions", json=_mission(hold_s=20.0))
    mission_id = reply.json()["id"]

    def kinds(kind: str) -> list[dict]:
        return [e for e in _events(client, mission_id) if e["kind"] == kind]

    wait_until(lambda: len(kinds("failsafe_set")) == 2, 20, "both failsafes armed")
    armed = {v.sysid: _timeouts(v)[-1] for v in vehicles}
    assert all(6.0 <= t <= 12.0 for t in armed.values()), ("3 s wall at 3x", armed)
    for v in vehicles:
        v.time_scale = 12.0

    def raised() -> set[int]:
        return {
            e["vehicle_id"] for e in kinds("failsafe_updated")
            if float(UPDATED.fullmatch(e["detail"])[2]) >= 2 * armed[e["vehicle_id"]]
        }  # fmt: skip

    wait_until(lambda: raised() == {1, 2}, 20, "both timeouts raised for the faster clock")
    view = _finish(client, mission_id)
    assert view["status"] == "completed", view["progress"]
    for event in kinds("failsafe_updated"):
        old_s, new_s, old_rate, new_rate = map(float, UPDATED.fullmatch(event["detail"]).groups())
        assert new_s > old_s * 1.1 or new_s < old_s / 2, event
        assert new_s == pytest.approx(3.0 * float(new_rate), abs=0.2), event
    for v in vehicles:
        sets = _timeouts(v)
        assert max(sets[:-1]) >= 2 * armed[v.sysid] and sets[-1] == 5.0, sets
        assert v.params == OWN, "the vehicle's own values restored, not an updated timeout"
    assert len(kinds("failsafe_restored")) == 2


def test_failsafe_off_leaves_the_parameters_alone(settings: Settings, fleet) -> None:
    settings.gcs_failsafe = False
    vehicles = fleet(2)
    with open_client(settings) as client:
        _connected(client, 2)
        reply = client.post("/api/v1/missions", json=_mission())
        assert _finish(client, reply.json()["id"])["status"] == "completed"
    assert all(not v.param_sets for v in vehicles)


def test_a_vehicle_that_clips_the_timeout_does_not_fly(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    vehicles[1].params["FS_GCS_TIMEOUT"] = 5.0
    vehicles[1].clip = {"FS_GCS_TIMEOUT": 5.0}
    _connected(client, 2)
    reply = client.post("/api/v1/missions", json=_mission())
    view = _finish(client, reply.json()["id"])
    v2 = view["progress"]["vehicles"]["2"]
    assert v2["phase"] == "failed" and "FS_GCS_TIMEOUT" in v2["detail"], v2
    assert not vehicles[1].armed


def test_interrupted_mission_found_then_resumed_with_no_task_done_twice(
    settings: Settings, fleet, tmp_path: Path
) -> None:
    """Stopped holding (LOITER) mid-mission, restarted on the same database, resumed."""
    settings.shutdown_action = "hold"
    vehicles = fleet(2)
    # Vehicle 1 flies waypoints 1, 3, 5 and vehicle 2 waypoints 2, 4: long legs for both,
    # so both are on their way (not landing) when the server stops after the first task.
    waypoints = [[10.0, 10.0, 5.0], [-10.0, 10.0, 5.0], [-60.0, 60.0, 5.0], [60.0, 60.0, 5.0],
                 [-60.0, 70.0, 5.0]]  # fmt: skip
    with open_client(settings) as client:
        _connected(client, 2)
        reply = client.post("/api/v1/missions", params={"method": "sequential"},
                            json=_mission(waypoints=waypoints))  # fmt: skip
        mission_id = reply.json()["id"]

        def one_done_both_flying() -> bool:
            p = client.get(f"/api/v1/missions/{mission_id}").json()["progress"]
            phases = {v["phase"] for v in p["vehicles"].values()}
            return p["tasks_done"] >= 1 and phases == {"flying"}

        wait_until(one_done_both_flying, 30, "a task done, both vehicles flying")
    assert all(v.armed for v in vehicles), "held in the air"
    with open_client(settings) as client:
        assert client.get(f"/api/v1/missions/{mission_id}").json()["status"] == "interrupted"
        wait_until(
            lambda: any(e["kind"] == "found" for e in _events(client, mission_id)), 15, "found"
        )
        found = next(e for e in _events(client, mission_id) if e["kind"] == "found")
        assert "vehicle 1 armed LOITER" in found["detail"], found
        assert all(v.armed and v.mode == 5 for v in vehicles), "found, not commanded"
        reply = client.post(f"/api/v1/missions/{mission_id}/resume")
        assert reply.status_code == 200, reply.text
        again = client.post(f"/api/v1/missions/{mission_id}/resume")
        assert again.status_code == 409
        view = _finish(client, mission_id)
        assert view["status"] == "completed", view["progress"]
        events = _events(client, mission_id)
    done = [e["task_id"] for e in events if e["kind"] == "done"]
    assert sorted(done) == sorted(view["progress"]["tasks"]), "every task done exactly once"
    kinds = [e["kind"] for e in events]
    assert "resuming" in kinds and kinds.count("rejoined") >= 1
    assert all(v.params == OWN and not v.armed for v in vehicles)


def test_resume_refused_when_a_vehicle_is_missing(settings: Settings, fleet) -> None:
    settings.shutdown_action = "hold"
    vehicles = fleet(2)
    with open_client(settings) as client:
        _connected(client, 2)
        reply = client.post("/api/v1/missions", json=_mission(hold_s=20.0))
        mission_id = reply.json()["id"]
        wait_until(lambda: all(v.armed for v in vehicles), 20, "both armed")
    vehicles[1].silent = True
    with open_client(settings) as client:
        _connected(client, 1)
        reply = client.post(f"/api/v1/missions/{mission_id}/resume")
        assert reply.status_code == 409
        assert "vehicles [2] are not connected" in reply.json()["detail"]
        reply = client.post(f"/api/v1/missions/{mission_id}/abort")
        assert reply.status_code == 200
        wait_until(lambda: not vehicles[0].armed, 20, "vehicle 1 landed by the abort")
        assert client.get(f"/api/v1/missions/{mission_id}").json()["status"] == "aborted"
