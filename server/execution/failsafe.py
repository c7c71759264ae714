"""The ground-station failsafe the server arms on each vehicle before it flies it.

ArduCopter watches heartbeats from system SYSID_MYGCS; with FS_GCS_ENABLE set,
an armed vehicle that hears none for FS_GCS_TIMEOUT seconds (of its own clock)
takes the action. The server makes its own system id the one watched, sets the
action (RTL by default) and a short timeout, and its heartbeat keeps the vehicle
quiet; if the server dies, every vehicle it flies returns and lands by itself.
The previous values are kept (in the mission's progress, so they survive a
crash) and written back when the server releases the vehicle.

The timeout is configured in wall seconds and written in the vehicle's seconds:
a simulator running at ``--speedup`` k counts k of its seconds per wall second,
so it gets k times the value (within ArduCopter's 2-120 s), and the server's
heartbeat, four times a second, stays well inside it. A real vehicle's clock runs at 1.
"""

from __future__ import annotations

import asyncio
from typing import Any

from server.mavlink.params import ParamClient
from server.mavlink.vehicles import VehicleRegistry

ACTIONS = {"rtl": 1, "land": 5}
"""Setting -> FS_GCS_ENABLE (ArduCopter: 1 always RTL, 5 always LAND)."""
TIMEOUT_RANGE_S = (2.0, 120.0)
"""FS_GCS_TIMEOUT's range in ArduCopter [s]."""
NAMES = ("SYSID_MYGCS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT")
RATE_WAIT_S = 3.0
"""Longest wait for enough telemetry to know a vehicle's clock rate [s, wall]."""

Saved = dict[str, dict[str, float]]
"""Parameter name -> {"value", "type"}: what to write back on release (JSON-friendly)."""


class FailsafeGuard:
    """Arms and restores the ground-station failsafe of vehicles."""

    def __init__(
        self,
        params: ParamClient,
        registry: VehicleRegistry,
        system_id: int,
        action: str,
        timeout_s: float,
    ) -> None:
        self.params = params
        self.registry = registry
        self.system_id = system_id
        self.action = action
        self.timeout_s = timeout_s

    async def vehicle_timeout_s(self, sysid: int) -> float:
        """The FS_GCS_TIMEOUT to write: ``timeout_s`` wall seconds on the vehicle's clock."""
        rate = None
        for _ in range(int(RATE_WAIT_S / 0.1)):
            state = self.registry.vehicles.get(sysid)
            rate = state.clock_rate() if state is not None else None
            if rate is not None:
                break
            await asyncio.sleep(0.1)
        low, high = TIMEOUT_RANGE_S
        return round(min(max(self.timeout_s * max(rate or 1.0, 1.0), low), high), 1)

    async def arm(self, sysid: int, saved: Saved | None = None) -> tuple[Saved, str]:
        """Set the failsafe on ``sysid``; returns the values to restore and what was done.

        ``saved``: values kept from an earlier arming (a resumed mission): the vehicle
        still holds the server's values then, which must not be taken for its own.
        """
        want = {
            "SYSID_MYGCS": float(self.system_id),
            "FS_GCS_ENABLE": float(ACTIONS[self.action]),
            "FS_GCS_TIMEOUT": await self.vehicle_timeout_s(sysid),
        }
        current = {name: await self.params.read(sysid, name) for name in NAMES}
        keep = saved or {n: {"value": p.value, "type": p.param_type} for n, p in current.items()}
        changes = []
        for name in NAMES:
            before = current[name]
            if before.value != want[name]:
                await self.params.set(sysid, name, want[name], before.param_type)
            changes.append(f"{name} {before.value:g}->{want[name]:g}")
        return keep, f"{self.action.upper()} after {want['FS_GCS_TIMEOUT']:g} s: " + ", ".join(
            changes
        )

    async def restore(self, sysid: int, saved: Saved) -> str:
        """Write ``saved`` back (the failsafe first, the watched ground station last)."""
        done = []
        for name in ("FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "SYSID_MYGCS"):
            if name in saved:
                entry = saved[name]
                await self.params.set(sysid, name, entry["value"], int(entry["type"]))
                done.append(f"{name} {entry['value']:g}")
        return ", ".join(done)


def saved_from(snapshot: dict[str, Any]) -> dict[int, Saved]:
    """The saved values in a stored progress snapshot, by vehicle id."""
    return {int(k): v for k, v in (snapshot.get("failsafe") or {}).items()}
