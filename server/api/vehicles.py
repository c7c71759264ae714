"""``/vehicles``: the fleet as discovered over MAVLink, and the allocators on offer."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

from missions.allocators import allocator_names
from server.api.deps import READ, RegistryDep, ServiceDep, SettingsDep
from server.mavlink.vehicles import VehicleRegistry
from server.settings import Settings

router = APIRouter(tags=["vehicles"])


def fleet(registry: VehicleRegistry, settings: Settings) -> list[dict[str, Any]]:
    """Every vehicle ever heard, by system id, marked connected when heard lately."""
    alive = {v.system_id for v in registry.alive(settings.vehicle_timeout_s)}
    return [{**v.public(), "connected": k in alive} for k, v in sorted(registry.vehicles.items())]


@router.get("/vehicles", dependencies=[READ])
async def list_vehicles(registry: RegistryDep, settings: SettingsDep) -> list[dict[str, Any]]:
    """Vehicles heard by heartbeat: id, mode, armed, position (ENU m), last seen."""
    return fleet(registry, settings)


@router.get("/allocators", dependencies=[READ])
async def list_allocators() -> list[str]:
    """Names accepted by ``POST /missions?method=``."""
    return allocator_names()


@router.get("/health")
async def health(service: ServiceDep, request: Request) -> dict[str, Any]:
    """``status`` ok once serving; ``planner`` ready once its workers have started.

    ``mavlink`` and ``gcs_router`` count the packets of the vehicle link and of the
    ground-station router by outcome (``accepted``, ``rejected``: malformed or, with
    signing, unsigned or wrongly signed; ``to_vehicles``, ``to_gcs``, ...).
    """
    state = request.app.state
    router = getattr(state, "router", None)
    return {
        "status": "ok",
        "planner": "ready" if service.planner.ready else "starting",
        "mavlink": dict(state.link.stats),
        "gcs_router": dict(router.stats) if router is not None else None,
    }
