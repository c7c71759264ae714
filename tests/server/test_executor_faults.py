"""Faults during a mission end it in bounded time with a clear record, never a hang."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from missions.plan import Plan
from server.planning import PlanningPool
from tests.server.conftest import wait_until
from tests.server.fake_vehicle import LOITER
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


def _doers(view: dict) -> dict[str, int | None]:
    """Task id -> the vehicle it ended with."""
    return {k: t["vehicle_id"] for k, t in view["progress"]["tasks"].items()}


def _kinds(client: TestClient, mission_id: int) -> list[str]:
    text = client.get(f"/api/v1/missions/{mission_id}/events").text
    return [json.loads(x[6:])["kind"] for x in text.splitlines() if x.startswith("data: ")]


def test_a_vehicle_that_refuses_to_arm_leaves_its_tasks_to_the_others(
    client: TestClient, fleet
) -> None:
    vehicles = fleet(2)
    vehicles[1].refuse_arm = True
    _connected(client, 2)
    reply = client.post("/api/v1/missions", params={"method": "sequential"}, json=_mission())
    assert reply.status_code == 201
    assert {r["vehicle_id"] for r in reply.json()["plan"]["routes"] if r["tasks"]} == {1, 2}
    view = _finish(client, reply.json()["id"])
    assert view["status"] == "completed", view["progress"]
    v2 = view["progress"]["vehicles"]["2"]
    assert v2["phase"] == "failed" and "COMPONENT_ARM_DISARM" in v2["detail"]
    assert view["progress"]["vehicles"]["1"]["phase"] == "landed"
    assert set(_doers(view).values()) == {1}
    assert {t["status"] for t in view["progress"]["tasks"].values()} == {"done"}
    kinds = _kinds(client, reply.json()["id"])
    assert kinds.index("vehicle_failed") < kinds.index("replanned")


def _fly_until_both_up(client: TestClient, hold_s: float = 0.5) -> int:
    reply = client.post(
        "/api/v1/missions", params={"method": "sequential"}, json=_mission(hold_s=hold_s)
    )
    assert reply.status_code == 201
    mission_id = int(reply.json()["id"])
    wait_until(
        lambda: all(
            v["phase"] == "flying"
            for v in client.get(f"/api/v1/missions/{mission_id}")
            .json()["progress"]["vehicles"]
            .values()
        ),
        20,
        "both vehicles to fly",
    )
    return mission_id


def test_a_vehicle_that_goes_silent_is_lost_and_its_tasks_flown_by_the_other(
    client: TestClient, fleet
) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    mission_id = _fly_until_both_up(client, hold_s=20.0)
    vehicles[1].silent = True
    view = _finish(client, mission_id)
    assert view["status"] == "completed", view["progress"]
    assert view["progress"]["vehicles"]["2"]["phase"] == "lost"
    assert {t["status"] for t in view["progress"]["tasks"].values()} == {"done"}
    assert "vehicle_lost" in _kinds(client, mission_id)


def test_a_ground_station_taking_a_vehicle_hands_its_tasks_over(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    mission_id = _fly_until_both_up(client, hold_s=20.0)
    vehicles[1].mode = LOITER  # what a ground station's DO_SET_MODE does
    view = _finish(client, mission_id)
    assert view["status"] == "completed", view["progress"]
    v2 = view["progress"]["vehicles"]["2"]
    assert v2["phase"] == "lost" and "LOITER" in v2["detail"]
    assert vehicles[1].mode == LOITER, "the server took the vehicle back"
    assert {t["status"] for t in view["progress"]["tasks"].values()} == {"done"}
    assert "vehicle_taken" in _kinds(client, mission_id)


def test_lossy_link_still_completes(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    for v in vehicles:
        v.drop_share = 0.3
    _connected(client, 2)
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 201
    view = _finish(client, reply.json()["id"])
    assert view["status"] == "completed", view["progress"]


def test_a_vehicle_lost_after_its_last_task_does_not_fail_the_mission(
    client: TestClient, fleet, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Nothing of the lost vehicle's is left to re-plan, so nobody else's route is touched.

    A re-plan in flight plans under a short budget; here it returns nothing at all (what
    an allocator out of time on a loaded machine may do), so a re-plan would leave the
    other vehicle's pending tasks unassigned and fail the mission.
    """
    plans: list[float | None] = []
    real = PlanningPool.plan

    async def no_replan(self, mission, method, seed, time_limit_s=None):  # type: ignore[no-untyped-def]
        plans.append(time_limit_s)
        if time_limit_s is not None:  # a re-plan in flight
            return Plan(method=method, routes=[])
        return await real(self, mission, method, seed, time_limit_s)

    monkeypatch.setattr(PlanningPool, "plan", no_replan)
    vehicles = fleet(2)
    vehicles[1].silent_after_land = True
    _connected(client, 2)
    near_2, far = [[6.0, 2.0, 5.0], [8.0, 2.0, 5.0]], [[-150.0, 150.0, 5.0], [-150.0, 160.0, 5.0]]
    waypoints = [[10.0, 10.0, 5.0], near_2[0], far[0], near_2[1], far[1]]  # 1, 2, 1, 2, 1
    mission = _mission(waypoints=waypoints)
    reply = client.post("/api/v1/missions", params={"method": "sequential"}, json=mission)
    assert reply.status_code == 201
    routes = {r["vehicle_id"]: len(r["tasks"]) for r in reply.json()["plan"]["routes"]}
    assert routes == {1: 3, 2: 2}, routes
    mission_id = reply.json()["id"]
    view = _finish(client, mission_id)
    assert view["status"] == "completed", view["progress"]
    v2 = view["progress"]["vehicles"]["2"]
    assert v2["phase"] == "lost" and "telemetry" in v2["detail"], v2
    assert view["progress"]["vehicles"]["1"]["phase"] == "landed"
    assert {t["status"] for t in view["progress"]["tasks"].values()} == {"done"}
    kinds = _kinds(client, mission_id)
    assert "vehicle_lost" in kinds and "replanning" not in kinds, (kinds, view["plan"])
    assert plans == [None], (plans, kinds)


def test_second_mission_on_the_same_vehicles_is_409(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    assert client.post("/api/v1/missions", json=_mission()).status_code == 201
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 409
    assert "vehicle 1 is flying mission 1" in reply.json()["detail"]
    assert len(client.get("/api/v1/missions").json()) == 1
