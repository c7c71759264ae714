"""WebSocket streams: the fleet, and one mission's state and events, at a bounded rate.

Beside the server-sent events of ``/live``. Each client has a queue of its own
of at most ``QUEUE_SIZE`` messages; a producer fills it at the asked rate, and
when the client reads slower than that the oldest message is dropped (each
message says how many were dropped so far), so a slow or stuck client costs
the server one bounded queue and never slows the executor. Mission events carry
their id: a client that reconnects with ``after=<last id>`` resumes where it was.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect

from server.api.deps import MAX_ID, MissionId
from server.api.vehicles import fleet
from server.auth import stream_allowed
from server.execution.lifecycle import ACTIVE
from server.service import MissionService

router = APIRouter(tags=["live"])

QUEUE_SIZE = 64
"""Messages a client may fall behind by before the oldest are dropped."""


class DropOldest:
    """A bounded FIFO for one reader: a put never waits; when full, the oldest goes."""

    def __init__(self, size: int = QUEUE_SIZE) -> None:
        self.items: deque[dict[str, Any]] = deque(maxlen=size)
        self.dropped = 0
        self._ready = asyncio.Event()

    def put(self, item: dict[str, Any]) -> None:
        if len(self.items) == self.items.maxlen:
            self.dropped += 1
        self.items.append(item)
        self._ready.set()

    async def get(self) -> dict[str, Any]:
        while not self.items:
            self._ready.clear()
            await self._ready.wait()
        return self.items.popleft()


@router.websocket("/ws/fleet")
async def fleet_stream(
    ws: WebSocket, hz: float = Query(4.0, gt=0, le=10, description="Messages per second.")
) -> None:
    """Every ``1/hz`` s: ``{"vehicles": [...as /vehicles], "dropped": n}``."""
    queue = DropOldest()
    registry, settings = ws.app.state.registry, ws.app.state.settings

    async def produce() -> None:
        while True:
            queue.put({"vehicles": fleet(registry, settings), "dropped": queue.dropped})
            await asyncio.sleep(1.0 / hz)

    await _pump(ws, queue, produce)


@router.websocket("/ws/missions/{mission_id}")
async def mission_stream(
    ws: WebSocket,
    mission_id: MissionId,
    after: int = Query(0, ge=0, le=MAX_ID, description="Resume after this event id."),
    hz: float = Query(4.0, gt=0, le=10, description="State messages per second."),
) -> None:
    """Each event once, in order (``{"event": {...}}``), and ``{"state": ...}`` at ``hz``.

    Ends after the mission has finished and every event was sent.
    """
    service: MissionService = ws.app.state.service
    queue = DropOldest()
    last = after

    async def events() -> None:
        nonlocal last
        for event in await asyncio.to_thread(service.store.events, mission_id, last):
            last = event.id
            queue.put({"event": _event(event), "dropped": queue.dropped})

    async def produce() -> None:
        while True:
            await events()
            live = service.live.get(mission_id)
            view = await asyncio.to_thread(service.view, mission_id) if live is None else None
            status = live.status.value if live is not None else (view or {}).get("status")
            tasks = live.snapshot()["tasks"] if live is not None else None
            queue.put({"state": status, "tasks": tasks, "dropped": queue.dropped})
            if live is None or live.status not in ACTIVE and live.finished():
                await service.writer.flush()  # the final events may still be on their way
                await events()
                queue.put({"end": True})
                return
            await asyncio.sleep(1.0 / hz)

    if await asyncio.to_thread(service.store.mission, mission_id) is None:
        await ws.close(code=4404, reason=f"no mission {mission_id}")
        return
    await _pump(ws, queue, produce)


async def _pump(
    ws: WebSocket, queue: DropOldest, produce: Callable[[], Coroutine[Any, Any, None]]
) -> None:
    """Send what ``produce`` queues until it ends (``{"end": true}``) or the client leaves."""
    if not stream_allowed(dict(ws.headers), dict(ws.query_params), ws.app.state):
        await ws.close(code=4401, reason="a valid bearer token is required")
        return
    await ws.accept()
    producer = asyncio.get_running_loop().create_task(produce())
    try:
        while True:
            message = await queue.get()
            await ws.send_json(message)
            if message.get("end"):
                await ws.close()
                return
    except WebSocketDisconnect:
        return
    finally:
        producer.cancel()


def _event(row: Any) -> dict[str, Any]:
    return {"id": row.id, "time_s": row.time_s, "kind": row.kind, "vehicle_id": row.vehicle_id,
            "task_id": row.task_id, "detail": row.detail}  # fmt: skip
