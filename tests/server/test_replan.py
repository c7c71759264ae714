"""Routes that change in flight: tasks added and cancelled, a task nobody left can do."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.server.conftest import wait_until
from tests.server.test_executor_faults import _finish, _fly_until_both_up, _kinds
from tests.server.test_missions_api import _connected, _mission


def test_tasks_added_in_flight_are_flown_and_a_cancelled_one_is_not(
    client: TestClient, fleet
) -> None:
    fleet(2)
    _connected(client, 2)
    mission_id = _fly_until_both_up(client, hold_s=10.0)
    base = f"/api/v1/missions/{mission_id}"
    chain = {"id": "extra", "position": [0.0, 15.0, 6.0],
             "tasks": [{"kind": "visit"}, {"kind": "visit", "duration_s": 1.0}]}  # fmt: skip
    added = client.post(f"{base}/tasks", json=chain)
    assert added.status_code == 201, added.text
    assert added.json()["tasks"] == ["extra/0", "extra/1"]
    assert client.post(f"{base}/tasks", json=chain).status_code == 422  # the id is taken
    undoable = {"id": "x", "position": [0.0, 9.0, 6.0], "tasks": [{"kind": "strike"}]}
    refused = client.post(f"{base}/tasks", json=undoable)
    assert refused.status_code == 422 and "strike" in refused.text
    open_ids = [k for k, t in client.get(base).json()["progress"]["tasks"].items()
                if t["status"] == "pending" and not k.startswith("extra")]  # fmt: skip
    gone = client.delete(f"{base}/tasks/{open_ids[-1]}")
    assert gone.status_code == 200, gone.text
    assert client.delete(f"{base}/tasks/nope/0").status_code == 404
    view = _finish(client, mission_id, timeout_s=90)
    tasks = view["progress"]["tasks"]
    assert view["status"] == "completed", view["progress"]
    assert tasks[open_ids[-1]]["status"] == "cancelled"
    assert tasks["extra/0"]["status"] == tasks["extra/1"]["status"] == "done"
    assert tasks["extra/0"]["done_s"] <= tasks["extra/1"]["reached_s"]  # the chain held
    assert {"tasks_added", "tasks_cancelled", "replanned"} <= set(_kinds(client, mission_id))
    late = client.delete(f"{base}/tasks/extra/0")
    assert late.status_code == 409 and "completed" in late.json()["detail"]


def test_a_task_no_remaining_vehicle_can_do_is_reported_and_the_rest_flown(
    client: TestClient, fleet
) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    mission = _mission(hold_s=20.0)
    mission["vehicles"] = [{"id": 1}, {"id": 2, "capabilities": {"visit": 1.0, "photo": 1.0}}]
    mission["targets"] = [{"id": "p", "position": [30.0, 30.0, 6.0], "tasks": [{"kind": "photo"}]}]
    reply = client.post("/api/v1/missions", params={"method": "sequential"}, json=mission)
    assert reply.status_code == 201, reply.text
    mission_id = reply.json()["id"]
    wait_until(
        lambda: client.get(f"/api/v1/missions/{mission_id}").json()["progress"]["vehicles"]["2"][
            "phase"
        ] == "flying",
        20,
        "vehicle 2 to fly",
    )  # fmt: skip
    vehicles[1].silent = True
    view = _finish(client, mission_id, timeout_s=90)
    tasks = view["progress"]["tasks"]
    assert tasks["p/0"]["status"] == "unassigned"
    assert {t["status"] for k, t in tasks.items() if k != "p/0"} == {"done"}
    assert view["status"] == "failed"  # not every task done; the others were
    assert "task_undoable" in _kinds(client, mission_id)
