"""``/live``: the fleet and one mission as server-sent events, at a bounded rate.

This is the stream the web view draws from; any client may follow it. Every
event carries the whole picture (the fleet, and the followed mission's state
and progress without its plan), so a client that misses one loses nothing.
The plan itself is read once from ``GET /missions/{id}``.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from server.api.deps import MAX_ID, READ, RegistryDep, ServiceDep, SettingsDep
from server.api.vehicles import fleet
from server.mavlink.vehicles import VehicleRegistry
from server.service import MissionService
from server.settings import Settings
from server.storage import MissionRow

router = APIRouter(tags=["live"])


@router.get("/live", dependencies=[READ])
async def live(
    request: Request,
    service: ServiceDep,
    registry: RegistryDep,
    settings: SettingsDep,
    mission_id: int | None = Query(
        None,
        ge=1,
        le=MAX_ID,
        description="Mission to follow; default the newest, switching when one is submitted.",
    ),
    hz: float = Query(4.0, gt=0, le=10, description="Events per second [Hz, wall clock]."),
    once: bool = Query(False, description="Send one event and close."),
) -> StreamingResponse:
    """Server-sent events, each ``{"vehicles": [...], "mission": {...} | null, "controller"}``."""
    follower = _Follower(service, registry, settings, mission_id)

    async def stream() -> AsyncIterator[str]:
        while True:
            yield "data: " + json.dumps(await follower.event()) + "\n\n"
            if once or await request.is_disconnected():
                return
            await asyncio.sleep(1.0 / hz)

    return StreamingResponse(
        stream(), media_type="text/event-stream", headers={"Cache-Control": "no-store"}
    )


class _Follower:
    """One client's view: which mission it follows, and that mission's stored record."""

    def __init__(
        self,
        service: MissionService,
        registry: VehicleRegistry,
        settings: Settings,
        mission_id: int | None,
    ) -> None:
        self.service, self.registry, self.settings = service, registry, settings
        self.fixed = mission_id
        self.row: MissionRow | None = None
        self.row_id: int | None = None
        self.row_was_live = False
        """Whether the row's mission was in memory at the last event (read it again once not)."""
        self.newest_stored: int | None = None

    async def event(self) -> dict[str, Any]:
        return {
            "vehicles": fleet(self.registry, self.settings),
            "mission": await self._mission(),
            "controller": self.settings.controller,
        }

    async def _target(self) -> int | None:
        if self.fixed is not None:
            return self.fixed
        if self.service.live:
            return max(self.service.live)
        if self.row_id is not None:  # it just finished, and left memory: stay on it
            return self.row_id
        if self.newest_stored is None:
            rows = await asyncio.to_thread(self.service.store.missions, 1)
            self.newest_stored = rows[0].id if rows else 0
        return self.newest_stored or None

    async def _mission(self) -> dict[str, Any] | None:
        target = await self._target()
        if target is None:
            return None
        live = self.service.live.get(target)
        left_memory = live is None and self.row_was_live
        if self.row_id != target or left_memory:  # a live mission's state is in memory
            self.row_id = target
            self.row = await asyncio.to_thread(self.service.store.mission, target)
        self.row_was_live = live is not None
        row = self.row
        if row is None:
            return None
        return {
            "id": row.id,
            "name": row.name,
            "method": row.method,
            "status": live.status if live is not None else row.status,
            "progress": live.snapshot() if live is not None else row.progress,
            "results": live.results() if live is not None and live.finished() else row.results,
            "roles": {str(v["id"]): v.get("role") for v in row.submitted.get("vehicles", [])},
            "radius_m": row.submitted.get("radius_m"),
        }
