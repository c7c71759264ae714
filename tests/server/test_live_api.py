"""``GET /live`` (the fleet and one mission as SSE) and the web view's static files at ``/``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

import server
from tests.server.conftest import wait_until


def _events(client: TestClient, query: str = "") -> list[dict[str, Any]]:
    reply = client.get(f"/api/v1/live?once=true{query}")
    assert reply.status_code == 200, reply.text
    assert reply.headers["content-type"].startswith("text/event-stream")
    blocks = [b for b in reply.text.split("\n\n") if b.strip()]
    return [json.loads(b.removeprefix("data: ")) for b in blocks]


def test_live_names_the_fleet_and_no_mission_before_any(client: TestClient, fleet) -> None:
    fleet(2)
    wait_until(lambda: len(_events(client)[0]["vehicles"]) == 2, 10, "two vehicles")
    (event,) = _events(client)
    assert event["mission"] is None
    assert event["controller"] == "ppo"
    assert [v["id"] for v in event["vehicles"]] == [1, 2]
    assert all(v["connected"] and len(v["position"]) == 3 for v in event["vehicles"])


def test_live_follows_the_newest_mission_with_roles(client: TestClient, fleet) -> None:
    fleet(2)
    wait_until(
        lambda: sum(v["position"] is not None for v in _events(client)[0]["vehicles"]) == 2,
        10,
        "two positions",
    )
    mission = {
        "name": "live",
        "hold_s": 0.5,
        "takeoff_alt_m": 5.0,
        "vehicles": [{"id": 1, "role": "scout"}, {"id": 2}],
        "waypoints": [[10.0, 10.0, 5.0], [-5.0, 12.0, 6.0]],
    }
    reply = client.post("/api/v1/missions", json=mission)
    assert reply.status_code == 201, reply.text
    mission_id = reply.json()["id"]
    (event,) = _events(client)
    live = event["mission"]
    assert live["id"] == mission_id and live["name"] == "live" and live["method"] == "hungarian"
    assert live["roles"] == {"1": "scout", "2": "generic"}
    assert live["progress"]["tasks_total"] == 2 and "plan" not in live
    wait_until(
        lambda: _events(client)[0]["mission"]["status"] == "completed", 60, "the mission to end"
    )
    done = _events(client, f"&mission_id={mission_id}")[0]["mission"]
    assert done["results"]["tasks_done"] == 2


def test_live_unknown_mission_is_null_and_rate_is_bounded(client: TestClient) -> None:
    assert _events(client, "&mission_id=99")[0]["mission"] is None
    assert client.get("/api/v1/live?hz=100").status_code == 422
    assert client.get("/api/v1/live?hz=0").status_code == 422


def test_live_streams_at_the_asked_rate(client: TestClient) -> None:
    start = time.monotonic()
    with client.stream("GET", "/api/v1/live?hz=10") as reply:
        events = []
        for line in reply.iter_lines():
            if line.startswith("data: "):
                events.append(json.loads(line.removeprefix("data: ")))
            if len(events) == 4:
                break
    elapsed = time.monotonic() - start
    assert all(e["vehicles"] == [] for e in events)
    assert 0.28 <= elapsed < 5.0, elapsed  # three 0.1 s gaps between four events


def test_page_and_its_scripts_are_served(client: TestClient) -> None:
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert 'src="js/main.js"' in page.text
    for path in ("/js/main.js", "/js/map.js", "/js/api.js", "/style.css"):
        assert client.get(path).status_code == 200, path
    static = Path(server.__file__).parent / "static"
    for path in static.rglob("*"):
        if path.suffix in (".html", ".js", ".css"):
            assert "://" not in path.read_text(), f"{path.name} names another host"
    assert client.get("/api/v1/health").json()["status"] == "ok"
    assert client.get("/openapi.json").status_code == 200


def test_a_followed_stream_sees_the_mission_end_after_it_leaves_memory(
    client: TestClient, fleet
) -> None:
    """What the web view follows: one stream, the newest mission, to its final state."""
    fleet(2)
    wait_until(
        lambda: sum(v["position"] is not None for v in _events(client)[0]["vehicles"]) == 2,
        10,
        "two positions",
    )
    mission = {"name": "follow", "hold_s": 0.5, "takeoff_alt_m": 5.0,
               "vehicles": [{"id": 1}, {"id": 2}], "waypoints": [[10.0, 10.0, 5.0]]}  # fmt: skip
    service = client.app.state.service  # type: ignore[attr-defined]
    statuses: list[str | None] = []
    after_memory = 0
    with client.stream("GET", "/api/v1/live", params={"hz": 10}, timeout=60) as stream:
        for line in stream.iter_lines():
            if not line.startswith("data: "):
                continue
            followed = json.loads(line.removeprefix("data: "))["mission"]
            statuses.append(followed["status"] if followed else None)
            if len(statuses) == 3:
                assert client.post("/api/v1/missions", json=mission).status_code == 201
            after_memory += len(statuses) > 3 and not service.flights
            if after_memory >= 5 or len(statuses) > 600:
                break
    assert statuses[-5:] == ["completed"] * 5, statuses[-20:]
