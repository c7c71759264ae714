"""``/plans``: plan a mission without flying it (what ``swarmlink allocate`` prints)."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException, Query

from missions.allocators import allocate
from missions.model import Mission
from server.api.deps import RegistryDep, SettingsDep
from server.service import require_allocator

router = APIRouter(tags=["plans"])


@router.post("/plans")
async def plan_mission(
    mission: Mission,
    registry: RegistryDep,
    settings: SettingsDep,
    method: str = Query("hungarian", description="Allocator name (see GET /allocators)."),
    seed: int = Query(0, description="Seed for randomised allocators."),
    time_limit_s: float | None = Query(None, gt=0, description="Allocator wall-time budget [s]."),
) -> dict[str, Any]:
    """The plan and its metrics; vehicles without a position take their reported one."""
    require_allocator(method)
    alive = registry.alive(settings.vehicle_timeout_s)
    planned = mission.with_positions({v.system_id: v.position for v in alive if v.position})
    missing = [v.id for v in planned.vehicles if v.position is None]
    if missing:
        raise HTTPException(
            409,
            detail=f"vehicles {missing} have no position: give one in the mission or connect them",
        )
    plan = await asyncio.to_thread(allocate, planned, method, seed=seed, time_limit_s=time_limit_s)
    return plan.model_dump(mode="json")
