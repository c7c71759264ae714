"""``/missions``: submit a mission, read it, pause / resume / abort it, follow its events."""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, StreamingResponse
from pydantic import BaseModel, ValidationError

from missions.model import Mission, Target
from missions.plan import Plan
from server import qgc_plan
from server.api.deps import READ, WRITE, MissionId, ServiceDep
from server.errors import SubmissionError

router = APIRouter(prefix="/missions", tags=["missions"])


class MissionCreated(BaseModel):
    """Answer to a submission."""

    id: int
    status: str
    plan: dict[str, Any]


SUBMISSION_BODY = {
    "requestBody": {
        "required": True,
        "description": "A mission (see the Mission schema). ``vehicles`` may be left out or "
        "empty: the mission then takes every connected vehicle no other mission holds. "
        "A QGroundControl .plan is taken too (Content-Type "
        f"{qgc_plan.MEDIA_TYPE}, or ?format=qgc-plan): the file itself, or "
        '``{"plan": <.plan>, "vehicles": [...], "name": ..., "hold_s": ...}``; its '
        "waypoints become visit tasks, its geofence the flight area, its rally points the "
        "rally list.",
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/Mission"}},
            qgc_plan.MEDIA_TYPE: {"schema": {"type": "object"}},
        },
    }
}


@router.post(
    "",
    status_code=201,
    response_model=MissionCreated,
    openapi_extra=SUBMISSION_BODY,
    dependencies=[WRITE],
)
async def submit_mission(
    request: Request,
    service: ServiceDep,
    method: str | None = Query(None, description="Allocator name (see GET /allocators)."),
    seed: int = Query(0, description="Seed for randomised allocators."),
    format: str | None = Query(
        None, description="'qgc-plan': the body is a QGroundControl .plan (see the body)."
    ),
    origin: str | None = Query(
        None,
        description="LAT,LON,ALT: geodetic origin of the mission's ENU frame for a .plan "
        "(default: its plannedHomePosition).",
    ),
) -> MissionCreated:
    """Validate, plan and start flying a mission; 409 if a vehicle it names is held."""
    as_plan = format == "qgc-plan" or request.headers.get("content-type", "").startswith(
        qgc_plan.MEDIA_TYPE
    )
    if format not in (None, "qgc-plan", "json"):
        raise SubmissionError(422, f"unknown format {format!r}: 'json' or 'qgc-plan'",
                              ["query", "format"])  # fmt: skip
    mission = _parse_submission(await request.body(), service.idle_vehicles(), as_plan,
                                _origin(origin))  # fmt: skip
    qgc_plan.require_flight_area(mission)
    mission_id, plan = await service.submit(mission, method, seed)
    return MissionCreated(id=mission_id, status="running", plan=plan)


def _origin(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise SubmissionError(422, f"origin {text!r}: expected LAT,LON,ALT",
                              ["query", "origin"]) from None  # fmt: skip
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise SubmissionError(422, f"origin {text!r} out of range", ["query", "origin"])
    return (lat, lon, alt)


def _parse_submission(
    body: bytes, idle: list[int], as_plan: bool = False,
    origin: tuple[float, float, float] | None = None,
) -> Mission:  # fmt: skip
    """The submitted mission; without vehicles, the idle ones (422s as FastAPI words them).

    With ``as_plan`` (or a body that is a .plan) the body is a QGC .plan submission.
    """
    try:
        data = json.loads(body)
    except (ValueError, UnicodeDecodeError) as exc:
        raise RequestValidationError(
            [{"type": "json_invalid", "loc": ["body"], "msg": f"invalid JSON: {exc}"}]
        ) from None
    if as_plan or (isinstance(data, dict) and data.get("fileType") == "Plan"):
        if not qgc_plan.is_plan(data):
            raise SubmissionError(422, 'expected a .plan ("fileType": "Plan") or '
                                  '{"plan": <.plan>, "vehicles": [...]}', ["body"])  # fmt: skip
        wrapped = data.get("vehicles") if "plan" in data else None
        if not wrapped and not idle:
            raise SubmissionError(409, "the mission names no vehicles and none is idle")
        data = qgc_plan.mission_from_plan(data, [{"id": k} for k in idle], origin)
    if isinstance(data, dict) and not data.get("vehicles"):
        if not idle:
            raise SubmissionError(409, "the mission names no vehicles and none is idle")
        data = {**data, "vehicles": [{"id": k} for k in idle]}
    try:
        return Mission.model_validate(data)
    except ValidationError as exc:
        raise RequestValidationError(
            [{**e, "loc": ["body", *e["loc"]]} for e in exc.errors(include_url=False)]
        ) from None


class TasksChanged(BaseModel):
    """Task ids added or cancelled."""

    tasks: list[str]


@router.post(
    "/{mission_id}/tasks", status_code=201, response_model=TasksChanged, dependencies=[WRITE]
)
async def add_tasks(mission_id: MissionId, target: Target, service: ServiceDep) -> TasksChanged:
    """Add a target and its task chain to a flying mission; its open tasks are re-planned."""
    return TasksChanged(tasks=service.add_target(mission_id, target))


@router.delete(
    "/{mission_id}/tasks/{task_id:path}", response_model=TasksChanged, dependencies=[WRITE]
)
async def cancel_task(mission_id: MissionId, task_id: str, service: ServiceDep) -> TasksChanged:
    """Cancel a task not yet started (and the rest of its chain); 409 once started."""
    return TasksChanged(tasks=service.cancel_task(mission_id, task_id))


@router.post("/{mission_id}/pause", dependencies=[WRITE])
async def pause_mission(mission_id: MissionId, service: ServiceDep) -> dict[str, Any]:
    """Hold the mission's airborne vehicles where they are; 409 unless running."""
    return await service.control(mission_id, "pause")


@router.post("/{mission_id}/resume", dependencies=[WRITE])
async def resume_mission(mission_id: MissionId, service: ServiceDep) -> dict[str, Any]:
    """Fly on from where the mission was paused; 409 unless paused."""
    return await service.control(mission_id, "resume")


@router.post("/{mission_id}/abort", dependencies=[WRITE])
async def abort_mission(mission_id: MissionId, service: ServiceDep) -> dict[str, Any]:
    """Cancel every unfinished task; the vehicles fly home and land. 409 once finished."""
    return await service.control(mission_id, "abort")


@router.get("", dependencies=[READ])
async def list_missions(service: ServiceDep) -> list[dict[str, Any]]:
    """The latest missions, newest first (id, name, status)."""
    return [
        {
            "id": r.id,
            "name": r.name,
            "status": service.live[r.id].status.value if r.id in service.live else r.status,
            "method": r.method,
        }
        for r in service.store.missions()
    ]


@router.get("/{mission_id}", dependencies=[READ])
async def get_mission(mission_id: MissionId, service: ServiceDep) -> dict[str, Any]:
    """State, progress, per-task status and (when finished) results of one mission."""
    view = service.view(mission_id)
    if view is None:
        raise HTTPException(404, detail=f"no mission {mission_id}")
    return view


@router.get("/{mission_id}/vehicles/{vehicle_id}/plan", dependencies=[READ])
async def vehicle_plan(mission_id: MissionId, vehicle_id: int, service: ServiceDep) -> Any:
    """One vehicle's planned route as a QGroundControl .plan (take-off, a waypoint per
    task, RTL; the mission's geofence and rally points); 409 without a geodetic origin."""
    row = service.store.mission(mission_id)
    if row is None:
        raise HTTPException(404, detail=f"no mission {mission_id}")
    mission = Mission.model_validate(row.submitted)
    if vehicle_id not in {v.id for v in mission.vehicles}:
        raise HTTPException(404, detail=f"vehicle {vehicle_id} is not in mission {mission_id}")
    plan = Plan.model_validate(row.plan)
    vehicle = mission.vehicle(vehicle_id)
    state = service.registry.vehicles.get(vehicle_id)
    start = vehicle.position or (state.position if state is not None else None)
    firmware = state.autopilot if state is not None and state.autopilot else None
    try:
        body = qgc_plan.plan_for_route(mission, plan.route(vehicle_id), start,
                                       *([firmware] if firmware else []))  # fmt: skip
    except ValueError as exc:
        raise HTTPException(409, detail=str(exc)) from None
    return JSONResponse(body, media_type=qgc_plan.MEDIA_TYPE, headers={
        "Content-Disposition": f'attachment; filename="mission-{mission_id}-vehicle-'
        f'{vehicle_id}.plan"'})  # fmt: skip


@router.get("/{mission_id}/events", dependencies=[READ])
async def mission_events(
    mission_id: MissionId,
    service: ServiceDep,
    follow: bool = Query(False, description="Keep streaming (SSE) until the mission ends."),
) -> StreamingResponse:
    """The mission's events as server-sent events."""
    if service.store.mission(mission_id) is None:
        raise HTTPException(404, detail=f"no mission {mission_id}")

    async def stream() -> AsyncIterator[str]:
        """Until the mission has left memory, which it does only once the writer has stored
        its last events: judged before each read, so the read after it gets them all (its
        state turns final before its final event is written)."""
        last = 0
        while True:
            stored = service.live.get(mission_id) is None
            for event in await asyncio.to_thread(service.store.events, mission_id, last):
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
            if not follow or stored:
                return
            await asyncio.sleep(0.5)

    return StreamingResponse(stream(), media_type="text/event-stream")
