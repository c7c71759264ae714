"""``/missions``: submit a mission, read its state, progress and results, follow its events."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import StreamingResponse
from pydantic import BaseModel

from missions.model import Mission
from server.api.deps import ServiceDep

router = APIRouter(prefix="/missions", tags=["missions"])


class MissionCreated(BaseModel):
    """Answer to a submission."""

    id: int
    status: str
    plan: dict[str, Any]


@router.post("", status_code=201, response_model=MissionCreated)
async def submit_mission(
    mission: Mission,
    service: ServiceDep,
    method: str | None = Query(None, description="Allocator name (see GET /allocators)."),
    seed: int = Query(0, description="Seed for randomised allocators."),
) -> MissionCreated:
    """Validate, plan and start flying a mission."""
    mission_id, plan = await service.submit(mission, method, seed)
    return MissionCreated(id=mission_id, status="running", plan=plan)


@router.get("")
async def list_missions(service: ServiceDep) -> list[dict[str, Any]]:
    """The latest missions, newest first (id, name, status)."""
    return [
        {
            "id": r.id,
            "name": r.name,
            "status": service.live[r.id].status if r.id in service.live else r.status,
            "method": r.method,
        }
        for r in service.store.missions()
    ]


@router.get("/{mission_id}")
async def get_mission(mission_id: int, service: ServiceDep) -> dict[str, Any]:
    """State, progress, per-task status and (when finished) results of one mission."""
    view = service.view(mission_id)
    if view is None:
        raise HTTPException(404, detail=f"no mission {mission_id}")
    return view


@router.get("/{mission_id}/events")
async def mission_events(
    mission_id: int,
    service: ServiceDep,
    follow: bool = Query(False, description="Keep streaming (SSE) until the mission ends."),
) -> StreamingResponse:
    """The mission's events as server-sent events."""
    if service.store.mission(mission_id) is None:
        raise HTTPException(404, detail=f"no mission {mission_id}")

    async def stream() -> AsyncIterator[str]:
        last = 0
        while True:
            for event in service.store.events(mission_id, last):
                last = event.id
                yield (
                    "data: "
                    + json.dumps(
                        {
                            "id": event.id,
                            "time_s": event.time_s,
                            "kind": event.kind,
                            "vehicle_id": event.vehicle_id,
                            "task_id": event.task_id,
                            "detail": event.detail,
                        }
                    )
                    + "\n\n"
                )
            live = service.live.get(mission_id)
            if not follow or live is None or live.status not in ("planned", "running"):
                return
            await asyncio.sleep(0.5)

    return StreamingResponse(stream(), media_type="text/event-stream")
