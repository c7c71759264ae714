"""The mission API against loopback fake vehicles: happy path and every kind of bad input."""

from __future__ import annotations

import json
from typing import Any

from fastapi.testclient import TestClient

from tests.server.conftest import wait_until


def _mission(n: int = 2, **extra: Any) -> dict[str, Any]:
    return {
        "name": "t",
        "hold_s": 0.5,
        "takeoff_alt_m": 5.0,
        "vehicles": [{"id": k} for k in range(1, n + 1)],
        "waypoints": [[10.0, 10.0, 5.0], [-5.0, 12.0, 6.0], [20.0, 5.0, 5.0]],
        **extra,
    }


def _connected(client: TestClient, n: int) -> None:
    wait_until(
        lambda: (
            sum(
                v["connected"] and v["position"] is not None
                for v in client.get("/api/v1/vehicles").json()
            )
            >= n
        ),
        10,
        f"{n} vehicles",
    )


def test_mission_flown_to_completion(client: TestClient, fleet) -> None:
    vehicles = fleet(2)
    _connected(client, 2)
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 201, reply.text
    mission_id = reply.json()["id"]
    wait_until(
        lambda: (
            client.get(f"/api/v1/missions/{mission_id}").json()["status"]
            not in ("planned", "running")
        ),
        60,
        "the mission to end",
    )
    view = client.get(f"/api/v1/missions/{mission_id}").json()
    assert view["status"] == "completed", view["progress"]
    assert view["progress"]["tasks_done"] == 3
    assert all(t["status"] == "done" for t in view["progress"]["tasks"].values())
    assert all(not v.armed and v.pos[2] < 0.1 for v in vehicles)
    rows = view["results"]["vehicles"]
    assert sum(r["tasks_done"] for r in rows) == 3
    assert all(r["distance_m"] > 5 for r in rows if r["tasks_assigned"])
    events = client.get(f"/api/v1/missions/{mission_id}/events").text
    assert events.count('"kind": "done"') == 3


def test_unknown_field_is_422_naming_it(client: TestClient) -> None:
    reply = client.post("/api/v1/missions", json=_mission(colour="red"))
    assert reply.status_code == 422
    assert "colour" in reply.text


def test_negative_speed_is_422(client: TestClient) -> None:
    m = _mission()
    m["vehicles"][0]["cruise_speed_mps"] = -1
    reply = client.post("/api/v1/missions", json=m)
    assert reply.status_code == 422
    assert "cruise_speed_mps" in reply.text


def test_malformed_json_is_422(client: TestClient) -> None:
    reply = client.post(
        "/api/v1/missions", content=b"{not json", headers={"content-type": "application/json"}
    )
    assert reply.status_code == 422


def test_task_no_vehicle_can_do_is_422(client: TestClient) -> None:
    m = _mission()
    m["waypoints"] = None
    m["targets"] = [{"id": "a", "position": [1, 1, 5], "tasks": [{"kind": "strike"}]}]
    reply = client.post("/api/v1/missions", json=m)
    assert reply.status_code == 422
    assert "strike" in reply.text


def test_waypoint_outside_bounds_is_422_and_nothing_stored(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    m = _mission()
    m["waypoints"][1] = [5000.0, 0.0, 10.0]
    reply = client.post("/api/v1/missions", json=m)
    assert reply.status_code == 422
    assert "wp2" in reply.text and "position" in reply.text
    assert client.get("/api/v1/missions").json() == []


def test_no_vehicle_connected_is_409(client: TestClient) -> None:
    reply = client.post("/api/v1/missions", json=_mission())
    assert reply.status_code == 409
    assert "no vehicle" in reply.json()["detail"]
    assert client.get("/api/v1/missions").json() == []


def test_vehicle_not_connected_is_409(client: TestClient, fleet) -> None:
    fleet(1)
    _connected(client, 1)
    reply = client.post("/api/v1/missions", json=_mission(n=3))
    assert reply.status_code == 409
    assert "[2, 3]" in reply.json()["detail"]


def test_unknown_allocator_is_422(client: TestClient, fleet) -> None:
    fleet(1)
    _connected(client, 1)
    reply = client.post("/api/v1/missions", params={"method": "nope"}, json=_mission(n=1))
    assert reply.status_code == 422
    assert "nope" in reply.text


def test_unknown_mission_is_404(client: TestClient) -> None:
    assert client.get("/api/v1/missions/99").status_code == 404


def test_live_positions_override_the_submitted_ones(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    m = _mission()
    for v in m["vehicles"]:
        v["position"] = [900.0, 900.0, 0.0]
    reply = client.post("/api/v1/missions", params={"method": "sequential"}, json=m)
    assert reply.status_code == 201, reply.text
    assert reply.json()["plan"]["metrics"]["total_distance_m"] < 200


def test_event_stream_follows_until_the_mission_ends(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    mission_id = client.post("/api/v1/missions", json=_mission()).json()["id"]
    kinds = []
    with client.stream(
        "GET", f"/api/v1/missions/{mission_id}/events", params={"follow": True}, timeout=60
    ) as stream:
        for line in stream.iter_lines():
            if line.startswith("data: "):
                kinds.append(json.loads(line.removeprefix("data: "))["kind"])
    assert kinds[:2] == ["planned", "running"] and kinds[-1] == "completed"
    assert kinds.count("done") == 3 and kinds.count("landed") == 2
