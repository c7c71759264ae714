"""``/plans``: plan a mission without flying it (what ``swarmlink allocate`` prints)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Query

from missions.model import Mission
from server.api.deps import WRITE, RegistryDep, ServiceDep, SettingsDep
from server.service import require_allocator
from server.validation import require_finite, require_limits

router = APIRouter(tags=["plans"])


@router.post("/plans", dependencies=[WRITE])
async def plan_mission(
    mission: Mission,
    registry: RegistryDep,
    settings: SettingsDep,
    service: ServiceDep,
    method: str = Query("hungarian", description="Allocator name (see GET /allocators)."),
    seed: int = Query(0, description="Seed for randomised allocators."),
    time_limit_s: float | None = Query(
        None,
        gt=0,
        allow_inf_nan=False,
        description="Allocator wall-time budget [s]; at most the server's plan_time_limit_s.",
    ),
) -> dict[str, Any]:
    """The plan and its metrics; vehicles without a position take their reported one.

    Planned in the server's bounded pool: 429 when it is full.
    """
    require_allocator(method)
    require_finite(mission)
    require_limits(mission, settings.max_vehicles, settings.max_tasks)
    alive = registry.alive(settings.vehicle_timeout_s)
    planned = mission.with_positions({v.system_id: v.position for v in alive if v.position})
    missing = [v.id for v in planned.vehicles if v.position is None]
    if missing:
        raise HTTPException(
            409,
            detail=f"vehicles {missing} have no position: give one in the mission or connect them",
        )
    plan = await service.planner.plan(planned, method, seed, time_limit_s)
    return plan.model_dump(mode="json")
