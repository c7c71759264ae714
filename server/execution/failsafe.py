"""The ground-station failsafe the server arms on each vehicle before it flies it.

ArduCopter watches heartbeats from system SYSID_MYGCS; with FS_GCS_ENABLE set,
an armed vehicle that hears none for FS_GCS_TIMEOUT seconds (of its own clock)
takes the action. The server makes its own system id the one watched, sets the
action (RTL by default) and a short timeout, and its heartbeat keeps the vehicle
quiet; if the server dies, every vehicle it flies returns and lands by itself.
The previous values are kept (in the mission's progress, so they survive a
crash) and written back when the server releases the vehicle.

PX4 has no watched id: any ground station's heartbeat keeps its datalink up, and
NAV_DLL_ACT (2 RTL, 3 land) is taken after COM_DL_LOSS_T seconds without one. The
parameters come from the vehicle's autopilot adapter (:mod:`server.autopilots`).

The timeout is configured in wall seconds and written in the vehicle's seconds:
a simulator running at ``--speedup`` k counts k of its seconds per wall second,
so it gets k times the value (within ArduCopter's 2-120 s). A real vehicle's
clock runs at 1. The rate is the one of the last few seconds, and it changes: a
SITL behind its speed-up on a loaded machine catches up later. So while a vehicle
flies, :meth:`FailsafeGuard.follow` is called every few seconds and rewrites the
timeout when the clock has sped up past it (or slowed to well under it).
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from typing import Any

from server.autopilots import FailsafeParams, adapter_for
from server.autopilots.px4 import INT_TYPES
from server.mavlink.params import ParamClient
from server.mavlink.vehicles import VehicleRegistry, VehicleState

log = logging.getLogger(__name__)

ACTIONS = {"rtl": 1, "land": 5}
"""Setting -> FS_GCS_ENABLE (ArduCopter: 1 always RTL, 5 always LAND)."""
TIMEOUT_RANGE_S = (2.0, 120.0)
"""FS_GCS_TIMEOUT's range in ArduCopter [s]."""
NAMES = ("SYSID_MYGCS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT")
"""ArduCopter's failsafe parameters (other autopilots: their adapter's)."""
RATE_WAIT_S = 3.0
"""Longest wait for enough telemetry to know a vehicle's clock rate [s, wall]."""
RAISE_ABOVE = 1.1
"""Rewrite when the timeout needed now exceeds the written one by this factor."""
LOWER_BELOW = 0.5
"""Rewrite when the timeout needed now is under this share of the written one."""
SHORT_BEATS = 3
"""Warn when even the longest timeout lasts fewer heartbeat periods of wall time."""

Saved = dict[str, dict[str, float]]
"""Parameter name -> {"value", "type"}: what to write back on release (JSON-friendly)."""


@dataclass(frozen=True)
class Written:
    """The FS_GCS_TIMEOUT the server last wrote on a vehicle, and the clock rate it was for."""

    timeout_s: float
    """[s, vehicle clock]."""
    rate: float
    """Vehicle seconds per wall second."""


def timeout_for(
    timeout_s: float, rate: float | None, limits: tuple[float, float] = TIMEOUT_RANGE_S
) -> float:
    """FS_GCS_TIMEOUT [s, vehicle] lasting ``timeout_s`` wall seconds at ``rate`` (None: 1)."""
    low, high = limits
    return round(min(max(timeout_s * max(rate or 1.0, 1.0), low), high), 1)


def _whole(value: float, param_type: int) -> float:
    """An integer parameter's timeout rounded up (PX4's COM_DL_LOSS_T is whole seconds)."""
    return float(math.ceil(value)) if param_type in INT_TYPES else value


def timeout_now(
    timeout_s: float, rate: float, written: float, limits: tuple[float, float] = TIMEOUT_RANGE_S
) -> float | None:
    """The FS_GCS_TIMEOUT to write now at ``rate``; None while ``written`` still fits.

    Too short a timeout sends the vehicle home between heartbeats, so any real excess
    is rewritten; a long one only delays the failsafe, so it waits for a halving.
    """
    needed = timeout_for(timeout_s, rate, limits)
    if needed > written * RAISE_ABOVE or needed < written * LOWER_BELOW:
        return needed
    return None


RATE_MIN_WALL_S = 1.0
"""Wall seconds of telemetry a clock rate is judged on before arming: over half a second a
vehicle that started starved (a busy machine) read as a third of its speed-up."""


def _rate(state: VehicleState | None) -> float | None:
    """The recent clock rate, else the one since the anchor (telemetry that paused)."""
    if state is None:
        return None
    recent = state.recent_clock_rate(min_wall_s=RATE_MIN_WALL_S)
    return recent if recent is not None else state.clock_rate(RATE_MIN_WALL_S)


class FailsafeGuard:
    """Arms and restores the ground-station failsafe of vehicles."""

    def __init__(
        self,
        params: ParamClient,
        registry: VehicleRegistry,
        system_id: int,
        action: str,
        timeout_s: float,
        heartbeat_s: float = 0.25,
    ) -> None:
        self.params = params
        self.registry = registry
        self.system_id = system_id
        self.action = action
        self.timeout_s = timeout_s
        self.heartbeat_s = heartbeat_s
        """The server's heartbeat period [s, wall] (``server.app.HEARTBEAT_PERIOD_S``)."""
        self.written: dict[int, Written] = {}
        """Per armed vehicle, the timeout written last (never the values saved to restore)."""
        self._warned: set[int] = set()

    def _params(self, sysid: int) -> FailsafeParams:
        state = self.registry.vehicles.get(sysid)
        return adapter_for(state.autopilot if state is not None else None).failsafe

    async def vehicle_timeout_s(self, sysid: int) -> tuple[float, float]:
        """The FS_GCS_TIMEOUT to write, ``timeout_s`` wall seconds on the vehicle's clock,
        and the clock rate it is for (1 when telemetry is too short to tell)."""
        rate = None
        for _ in range(int(RATE_WAIT_S / 0.1)):
            rate = _rate(self.registry.vehicles.get(sysid))
            if rate is not None:
                break
            await asyncio.sleep(0.1)
        limits = self._params(sysid).timeout_range_s
        return timeout_for(self.timeout_s, rate, limits), rate or 1.0

    async def arm(self, sysid: int, saved: Saved | None = None) -> tuple[Saved, str]:
        """Set the failsafe on ``sysid``; returns the values to restore and what was done.

        ``saved``: values kept from an earlier arming (a resumed mission): the vehicle
        still holds the server's values then, which must not be taken for its own.
        """
        self.written.pop(sysid, None)
        self._warned.discard(sysid)
        fp = self._params(sysid)
        timeout, rate = await self.vehicle_timeout_s(sysid)
        want = {fp.action: float(fp.actions[self.action]), fp.timeout: timeout}
        if fp.watched is not None:
            want[fp.watched] = float(self.system_id)
        current = {name: await self.params.read(sysid, name) for name in fp.names}
        want[fp.timeout] = timeout = _whole(timeout, current[fp.timeout].param_type)
        keep = saved or {n: {"value": p.value, "type": p.param_type} for n, p in current.items()}
        changes = []
        for name in fp.names:
            before = current[name]
            if before.value != want[name]:
                await self.params.set(sysid, name, want[name], before.param_type)
            changes.append(f"{name} {before.value:g}->{want[name]:g}")
        self.written[sysid] = Written(timeout, rate)
        return keep, f"{self.action.upper()} after {timeout:g} s: " + ", ".join(changes)

    async def follow(self, sysid: int, saved: Saved) -> list[tuple[str, str]]:
        """Rewrite ``sysid``'s FS_GCS_TIMEOUT if its clock rate moved past the written one.

        Returns the events to record, as (kind, detail): ``failsafe_updated`` for a
        rewrite, ``failsafe_short`` (once per arming) when even ArduCopter's longest
        timeout lasts under ``SHORT_BEATS`` heartbeats of wall time. ``saved`` gives the
        parameter's type only; it is never changed. Nothing for a vehicle not armed here.
        """
        written = self.written.get(sysid)
        state = self.registry.vehicles.get(sysid)
        rate = state.recent_clock_rate() if state is not None else None
        if written is None or rate is None:
            return []
        events = []
        fp = self._params(sysid)
        new = timeout_now(self.timeout_s, rate, written.timeout_s, fp.timeout_range_s)
        if new is not None and fp.timeout in saved:
            kind = int(saved[fp.timeout]["type"])
            new = _whole(new, kind)
            await self.params.set(sysid, fp.timeout, new, kind)
            self.written[sysid] = Written(new, rate)
            detail = (
                f"{fp.timeout} {written.timeout_s:g} -> {new:g} s "
                f"(clock {written.rate:.1f}x -> {rate:.1f}x)"
            )
            log.info("vehicle %d: %s", sysid, detail)
            events.append(("failsafe_updated", detail))
        longest = fp.timeout_range_s[1] / rate
        if longest < SHORT_BEATS * self.heartbeat_s and sysid not in self._warned:
            self._warned.add(sysid)
            detail = (
                f"clock {rate:.0f}x: {fp.timeout} {fp.timeout_range_s[1]:g} s lasts "
                f"{longest:.2f} s of wall time, under {SHORT_BEATS} heartbeats"
            )
            log.warning("vehicle %d: %s", sysid, detail)
            events.append(("failsafe_short", detail))
        return events

    async def restore(self, sysid: int, saved: Saved) -> str:
        """Write ``saved`` back (the failsafe first, the watched ground station last)."""
        self.written.pop(sysid, None)
        done = []
        fp = self._params(sysid)
        for name in (fp.action, fp.timeout, *([fp.watched] if fp.watched else [])):
            if name in saved:
                entry = saved[name]
                await self.params.set(sysid, name, entry["value"], int(entry["type"]))
                done.append(f"{name} {entry['value']:g}")
        return ", ".join(done)


def saved_from(snapshot: dict[str, Any]) -> dict[int, Saved]:
    """The saved values in a stored progress snapshot, by vehicle id."""
    return {int(k): v for k, v in (snapshot.get("failsafe") or {}).items()}
