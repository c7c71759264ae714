"""Dependencies shared by the routers, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Request

from server.auth import require_read, require_write
from server.mavlink.vehicles import VehicleRegistry
from server.service import MissionService
from server.settings import Settings


def get_service(request: Request) -> MissionService:
    return request.app.state.service  # type: ignore[no-any-return]


def get_registry(request: Request) -> VehicleRegistry:
    return request.app.state.registry  # type: ignore[no-any-return]


def get_settings(request: Request) -> Settings:
    return request.app.state.settings  # type: ignore[no-any-return]


MAX_ID = 2**53
"""Largest id the API takes (any database's integer key holds it; JSON numbers too)."""
MissionId = Annotated[int, Path(ge=1, le=MAX_ID, description="Mission id.")]

ServiceDep = Annotated[MissionService, Depends(get_service)]
RegistryDep = Annotated[VehicleRegistry, Depends(get_registry)]
SettingsDep = Annotated[Settings, Depends(get_settings)]

WRITE = Depends(require_write)
"""On every mutating endpoint: the bearer token, when the server requires one."""
READ = Depends(require_read)
"""On every read-only endpoint: the token too, unless ``open_reads``."""
