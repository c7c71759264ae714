"""Dependencies shared by the routers, as ``Annotated`` aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from server.mavlink.vehicles import VehicleRegistry
from server.service import MissionService
from server.settings import Settings


def get_service(request: Request) -> MissionService:
    return request.app.state.service  # type: ignore[no-any-return]


def get_registry(request: Request) -> VehicleRegistry:
    return request.app.state.registry  # type: ignore[no-any-return]


def get_settings(request: Request) -> Settings:
    return request.app.state.settings  # type: ignore[no-any-return]


ServiceDep = Annotated[MissionService, Depends(get_service)]
RegistryDep = Annotated[VehicleRegistry, Depends(get_registry)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
