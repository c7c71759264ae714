"""Faults during a mission end it in bounded time with a clear record, never a hang."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.server.conftest import wait_until
from tests.server.test_missions_api import _connected, _mission


def _finish(client: TestClient, mission_id: int, timeout_s: float = 60) -> dict:
    wait_until(
        lambda: (
            client.get(f"/api/v1/missions/{mission_id}").json()["status"]
            not in ("planned", "running")
        ),
        timeout_s,
        "the mission to end",
    )
    return client.get(f"/api/v1/missions/{mission_id}").json()


def test_vehicle_that_refuses_to_arm_fails_its_tasks(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    vehicles[1].refuse_arm = True
    _connected(client, 2)
    reply = client.post("/api/v1/missions", params={"method": "sequential"}, json=_mission())
    assert reply.status_code == 201
    view = _finish(client, reply.json()["id"])
    assert view["status"] == "failed"
    v2 = view["progress"]["vehicles"]["2"]
    assert v2["phase"] == "failed" and "COMPONENT_ARM_DISARM" in v2["detail"]
    assert view["progress"]["vehicles"]["1"]["phase"] == "landed"
    statuses = {t["vehicle_id"]: set() for t in view["progress"]["tasks"].values()}
    for t in view["progress"]["tasks"].values():
        statuses[t["vehicle_id"]].add(t["status"])
    assert statuses[1] == {"done"} and statuses[2] == {"failed"}


def test_vehicle_that_goes_silent_is_lost(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    reply = client.post("/api/v1/missions", params={"method": "sequential"}, json=_mission())
    assert reply.status_code == 201
    mission_id = reply.json()["id"]
    wait_until(
        lambda: (
            client.get(f"/api/v1/missions/{mission_id}").json()["progress"]["vehicles"]["2"][
                "phase"
            ]
            == "flying"
        ),
        20,
        "vehicle 2 to fly",
    )
    vehicles[1].silent = True
    view = _finish(client, mission_id)
    assert view["status"] == "failed"
    assert view["progress"]["vehicles"]["2"]["phase"] == "lost"
    events = client.get(f"/api/v1/missions/{mission_id}/events").text
    assert '"kind": "vehicle_lost"' in events


def test_lossy_link_still_completes(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    for v in vehicles:
        v.drop_share = 0.3
    _connected(client, 2)
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 201
    view = _finish(client, reply.json()["id"])
    assert view["status"] == "completed", view["progress"]


def test_second_mission_while_flying_is_409(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    assert client.post("/api/v1/missions", json=_mission()).status_code == 201
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 409
    assert "already flying" in reply.json()["detail"]
    assert len(client.get("/api/v1/missions").json()) == 1
