"""WebSocket streams: the fleet, a mission's events in order, resume, bounded queues."""

from __future__ import annotations

import asyncio

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from server.api.streams import DropOldest
from tests.server.test_executor_faults import _finish
from tests.server.test_missions_api import _connected, _mission


def test_a_full_queue_drops_its_oldest_messages() -> None:
    async def main() -> list[int]:
        queue = DropOldest(3)
        for k in range(5):
            queue.put({"k": k})
        assert queue.dropped == 2
        return [(await queue.get())["k"] for _ in range(3)]

    assert asyncio.run(main()) == [2, 3, 4]


def test_the_fleet_stream_shows_every_vehicle(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    with client.websocket_connect("/api/v1/ws/fleet?hz=10") as ws:
        message = ws.receive_json()
    assert sorted(v["id"] for v in message["vehicles"]) == [1, 2]
    assert message["dropped"] == 0


def test_mission_events_come_in_order_and_a_client_resumes_after_an_id(
    client: TestClient, fleet
) -> None:
    fleet(2)
    _connected(client, 2)
    mission_id = client.post("/api/v1/missions", json=_mission()).json()["id"]
    with client.websocket_connect(f"/api/v1/ws/missions/{mission_id}?hz=10") as ws:
        events = _events_until_end(ws)
    ids = [e["id"] for e in events]
    assert ids == sorted(set(ids)) and events[-1]["kind"] == "completed"
    assert _finish(client, mission_id)["status"] == "completed"
    with client.websocket_connect(f"/api/v1/ws/missions/{mission_id}?after={ids[2]}") as ws:
        again = _events_until_end(ws)
    assert [e["id"] for e in again] == ids[3:]
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect("/api/v1/ws/missions/999") as ws:
            ws.receive_json()


def _events_until_end(ws) -> list[dict]:
    events = []
    for _ in range(10000):
        message = ws.receive_json()
        if "event" in message:
            events.append(message["event"])
        if message.get("end"):
            return events
    raise AssertionError("the stream did not end")
