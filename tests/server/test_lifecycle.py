"""The mission life cycle: pause, resume, abort, illegal changes, missions side by side."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from server.execution.lifecycle import TRANSITIONS, IllegalTransition, MissionState, check
from tests.server.conftest import wait_until
from tests.server.fake_vehicle import GUIDED, LAND, LOITER
from tests.server.test_executor_faults import _finish
from tests.server.test_missions_api import _connected, _mission

S = MissionState


def test_the_life_cycle_allows_only_its_arrows() -> None:
    check(S.RUNNING, S.PAUSED)
    check(S.PAUSED, S.RUNNING)
    check(S.INTERRUPTED, S.RUNNING)  # resumable after a crash
    for final in (S.COMPLETED, S.ABORTED, S.FAILED):
        assert TRANSITIONS[final] == frozenset()
        with pytest.raises(IllegalTransition, match=f"mission is {final.value}"):
            check(final, S.RUNNING)
    with pytest.raises(IllegalTransition):
        check(S.PLANNED, S.PAUSED)


def _status(client: TestClient, mission_id: int) -> str:
    return str(client.get(f"/api/v1/missions/{mission_id}").json()["status"])


def _airborne(client: TestClient, mission_id: int) -> bool:
    phases = client.get(f"/api/v1/missions/{mission_id}").json()["progress"]["vehicles"]
    return all(v["phase"] == "flying" for v in phases.values())


def _events(client: TestClient, mission_id: int) -> list[dict]:
    text = client.get(f"/api/v1/missions/{mission_id}/events").text
    return [json.loads(line[6:]) for line in text.splitlines() if line.startswith("data: ")]


def test_pause_holds_the_vehicles_and_resume_finishes_the_mission(
    client: TestClient, fleet
) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    mission_id = client.post("/api/v1/missions", json=_mission(hold_s=2.0)).json()["id"]
    wait_until(lambda: _airborne(client, mission_id), 20, "both vehicles flying")
    assert client.post(f"/api/v1/missions/{mission_id}/resume").status_code == 409
    reply = client.post(f"/api/v1/missions/{mission_id}/pause")
    assert reply.status_code == 200 and reply.json()["status"] == "paused", reply.text
    wait_until(lambda: all(v.mode == LOITER for v in vehicles), 10, "both in LOITER")
    again = client.post(f"/api/v1/missions/{mission_id}/pause")
    assert again.status_code == 409 and "is paused" in again.json()["detail"]
    done_at_pause = client.get(f"/api/v1/missions/{mission_id}").json()["progress"]["tasks_done"]
    wait_until(lambda: all(max(map(abs, v.vel)) < 0.05 for v in vehicles), 10, "both holding")
    held = [list(v.pos) for v in vehicles]
    assert _status(client, mission_id) == "paused"
    view = client.get(f"/api/v1/missions/{mission_id}").json()
    assert view["progress"]["tasks_done"] == done_at_pause
    assert all(v.distance_to(tuple(p)) < 0.5 for v, p in zip(vehicles, held, strict=True))
    assert client.post(f"/api/v1/missions/{mission_id}/resume").status_code == 200
    wait_until(lambda: all(v.mode in (GUIDED, LAND) for v in vehicles), 10, "back in GUIDED")
    view = _finish(client, mission_id)
    assert view["status"] == "completed", view["progress"]
    tick = view["progress"]["tick_ms"]
    assert tick["ticks"] > 10 and 0 < tick["p50"] <= tick["p99"] <= tick["max"]
    kinds = [e["kind"] for e in _events(client, mission_id)]
    assert kinds.index("paused") < kinds.index("running", kinds.index("paused"))
    finished = client.post(f"/api/v1/missions/{mission_id}/abort")
    assert finished.status_code == 409 and "is completed" in finished.json()["detail"]


def test_abort_lands_every_vehicle_and_cancels_what_is_left(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    mission_id = client.post("/api/v1/missions", json=_mission(hold_s=600.0)).json()["id"]
    wait_until(lambda: _airborne(client, mission_id), 20, "both vehicles flying")
    assert client.post(f"/api/v1/missions/{mission_id}/abort").status_code == 200
    view = _finish(client, mission_id)
    assert view["status"] == "aborted"
    assert all((v.mode, v.armed, v.phase) == (LAND, False, "ground") for v in vehicles)
    statuses = {t["status"] for t in view["progress"]["tasks"].values()}
    assert statuses == {"cancelled"}, statuses
    assert {p["phase"] for p in view["progress"]["vehicles"].values()} == {"landed"}
    kinds = [e["kind"] for e in _events(client, mission_id)]
    assert "aborting" in kinds and kinds[-1] == "aborted"
    assert client.post("/api/v1/missions/999/abort").status_code == 404


def test_two_missions_fly_at_once_on_disjoint_vehicles(client: TestClient, fleet) -> None:
    fleet(3)
    _connected(client, 3)
    first = client.post("/api/v1/missions", json=_mission(1))
    assert first.status_code == 201, first.text
    taken = client.post("/api/v1/missions", json={**_mission(3)})
    assert taken.status_code == 409 and "vehicle 1 is flying mission 1" in taken.json()["detail"]
    rest = client.post("/api/v1/missions", json={**_mission(), "vehicles": []})
    assert rest.status_code == 201, rest.text
    assert sorted(r["vehicle_id"] for r in rest.json()["plan"]["routes"]) == [2, 3]
    none_left = client.post("/api/v1/missions", json={**_mission(), "vehicles": []})
    assert none_left.status_code == 409 and "none is idle" in none_left.json()["detail"]
    for mission_id in (first.json()["id"], rest.json()["id"]):
        assert _finish(client, mission_id)["status"] == "completed"
    assert client.app.state.service.flights == {}  # type: ignore[attr-defined]
