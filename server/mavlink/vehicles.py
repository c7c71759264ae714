"""What the server knows about each vehicle: only what it heard over MAVLink.

Positions are kept in mission ENU (converted once, in :mod:`missions.frames`);
``time_s`` is the vehicle's own clock (``time_boot_ms``), which every control
and task timing decision uses so results do not depend on the sim speed-up.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missions.frames import ned_to_enu
from server.autopilots import Autopilot, adapter_for
from server.mavlink.link import Address

log = logging.getLogger(__name__)

_NOT_VEHICLES = {mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER}
CLOCK_WINDOW_S = 3.0
"""How far back the recent clock rate looks [s, wall]."""
CLOCK_SAMPLE_S = 0.1
"""Least wall time between two clock samples kept for the recent rate [s]."""
CLOCK_SAMPLES = int(CLOCK_WINDOW_S / CLOCK_SAMPLE_S) + 2
"""Samples kept: enough to span the window whatever the telemetry rate."""


@dataclass
class VehicleState:
    """Latest telemetry of one vehicle."""

    system_id: int
    address: Address
    mode: str = "UNKNOWN"
    """The role its mode plays, in the server's (ArduPilot's) names: GUIDED, LOITER, LAND, ..."""
    native_mode: str = "UNKNOWN"
    """Its mode as its autopilot names it (PX4: OFFBOARD, LOITER for AUTO.LOITER, ...)."""
    autopilot: int | None = None
    """MAV_AUTOPILOT of its heartbeat (ArduPilot, PX4, ...); None before the first one."""
    home_amsl_m: float | None = None
    """Altitude of its home [m AMSL], from GLOBAL_POSITION_INT (alt - relative_alt)."""
    armed: bool = False
    position: tuple[float, float, float] | None = None
    """Position [m; mission ENU]."""
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Velocity [m/s; ENU]."""
    time_s: float = 0.0
    """Vehicle clock of the latest position [s since its boot]."""
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Roll, pitch, yaw [rad] of the FRD body in NED, as ATTITUDE reports them."""
    body_rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Body rates [rad/s; FRD], as ATTITUDE reports them."""
    lat_deg: float | None = None
    lon_deg: float | None = None
    battery_pct: int | None = None
    heartbeats: int = 0
    """Heartbeats heard so far: mode and armed are as fresh as the latest one."""
    last_seen: float = field(default_factory=time.monotonic)
    """Wall clock (monotonic) of the latest message [s]."""
    clock_anchor: tuple[float, float] | None = None
    """(wall [s, monotonic], vehicle clock [s]) of the first position since its clock started."""
    clock_samples: deque[tuple[float, float]] = field(
        default_factory=lambda: deque(maxlen=CLOCK_SAMPLES)
    )
    """(wall [s, monotonic], vehicle clock [s]) of recent positions, ``CLOCK_SAMPLE_S`` apart."""
    position_wall: float = 0.0
    """Wall clock (monotonic) of the latest position [s]."""

    def note_clock(self, wall: float, clock_s: float) -> None:
        """Record a position's times; a clock gone backwards (a rebooted vehicle) starts over."""
        if self.clock_anchor is None or clock_s < self.time_s:
            self.clock_anchor = (wall, clock_s)
            self.clock_samples.clear()
        if not self.clock_samples or wall - self.clock_samples[-1][0] >= CLOCK_SAMPLE_S:
            self.clock_samples.append((wall, clock_s))
        self.time_s, self.position_wall = clock_s, wall

    def clock_rate(self, min_wall_s: float = 0.5) -> float | None:
        """Vehicle seconds per wall second since the anchor (a SITL's speed-up); None: too soon."""
        if self.clock_anchor is None:
            return None
        wall0, clock0 = self.clock_anchor
        elapsed = self.position_wall - wall0
        if elapsed < min_wall_s:
            return None
        return (self.time_s - clock0) / elapsed

    def recent_clock_rate(
        self, window_s: float = CLOCK_WINDOW_S, min_wall_s: float = 0.5
    ) -> float | None:
        """Vehicle seconds per wall second over the last ``window_s`` of wall time.

        Follows a speed-up that changes (a loaded SITL catching up, a new ``--speedup``),
        which the rate since the anchor averages away. None: under ``min_wall_s`` of samples.
        """
        if not self.clock_samples:
            return None
        wall1, clock1 = self.clock_samples[-1]
        wall0, clock0 = next(s for s in self.clock_samples if s[0] >= wall1 - window_s)
        if wall1 - wall0 < min_wall_s:
            return None
        return (clock1 - clock0) / (wall1 - wall0)

    @property
    def adapter(self) -> Autopilot:
        """Its autopilot's adapter (ArduPilot's until a heartbeat says otherwise)."""
        return adapter_for(self.autopilot)

    def public(self) -> dict[str, object]:
        """The JSON-friendly view served by the API."""
        return {
            "id": self.system_id,
            "mode": self.mode,
            "autopilot": self.adapter.name,
            "native_mode": self.native_mode,
            "armed": self.armed,
            "position": self.position,
            "velocity": self.velocity,
            "time_s": self.time_s,
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "battery_pct": self.battery_pct,
            "last_seen_s_ago": round(time.monotonic() - self.last_seen, 3),
        }


Predicate = Callable[[mavlink2.MAVLink_message], bool]


class VehicleRegistry:
    """Vehicles discovered by heartbeat, updated through a message-type dispatch table."""

    def __init__(self) -> None:
        self.vehicles: dict[int, VehicleState] = {}
        self._position_events: set[asyncio.Event] = set()
        self._waiters: list[tuple[int, Predicate, asyncio.Future[mavlink2.MAVLink_message]]] = []
        self._table: dict[str, Callable[[VehicleState, mavlink2.MAVLink_message], None]] = {
            "HEARTBEAT": self._heartbeat,
            "LOCAL_POSITION_NED": self._local_position,
            "GLOBAL_POSITION_INT": self._global_position,
            "SYS_STATUS": self._sys_status,
            "ATTITUDE": self._attitude,
        }

    def handle(self, msg: mavlink2.MAVLink_message, addr: Address) -> None:
        """Update state from one message and wake whoever waits for it."""
        sysid = msg.get_srcSystem()
        if msg.get_srcComponent() != mavlink2.MAV_COMP_ID_AUTOPILOT1:
            return
        state = self.vehicles.get(sysid)
        if state is None:
            if msg.get_type() != "HEARTBEAT" or msg.type in _NOT_VEHICLES:
                return
            state = self.vehicles[sysid] = VehicleState(system_id=sysid, address=addr)
            log.info("vehicle %d discovered at %s:%d", sysid, *addr)
        state.last_seen = time.monotonic()
        state.address = addr
        handler = self._table.get(msg.get_type())
        if handler is not None:
            handler(state, msg)
        self._resolve_waiters(sysid, msg)

    def position_event(self) -> asyncio.Event:
        """An event set on every LOCAL_POSITION_NED, for one waiter to clear (one per executor)."""
        event = asyncio.Event()
        self._position_events.add(event)
        return event

    def drop_position_event(self, event: asyncio.Event) -> None:
        self._position_events.discard(event)

    def alive(self, timeout_s: float) -> list[VehicleState]:
        """Vehicles heard from within ``timeout_s`` of wall time."""
        now = time.monotonic()
        return [v for _, v in sorted(self.vehicles.items()) if now - v.last_seen <= timeout_s]

    async def expect(
        self,
        sysid: int,
        predicate: Predicate,
        timeout_s: float,
        vehicle_s: float | None = None,
        cap_s: float | None = None,
    ) -> mavlink2.MAVLink_message:
        """Wait (bounded) for a message from ``sysid`` matching ``predicate``.

        Without ``vehicle_s`` the wait ends after ``timeout_s`` of wall time. With it,
        the wait also lasts until the vehicle's clock, as heard here, has advanced by
        ``vehicle_s``: a loaded vehicle (or a server slow to read its socket) gets the
        time it needs, since its telemetry queues behind the answer awaited. A vehicle
        silent for ``timeout_s`` gets no longer, and ``cap_s`` [s wall] bounds the wait
        for one that talks but whose clock stopped.
        """
        future: asyncio.Future[mavlink2.MAVLink_message] = (
            asyncio.get_running_loop().create_future()
        )
        entry = (sysid, predicate, future)
        self._waiters.append(entry)
        try:
            if vehicle_s is None:
                return await asyncio.wait_for(future, timeout_s)
            return await self._wait_vehicle_time(future, sysid, timeout_s, vehicle_s, cap_s)
        finally:
            self._waiters.remove(entry)

    async def _wait_vehicle_time(
        self,
        future: asyncio.Future[mavlink2.MAVLink_message],
        sysid: int,
        wall_s: float,
        vehicle_s: float,
        cap_s: float | None,
    ) -> mavlink2.MAVLink_message:
        start_wall = time.monotonic()
        start_clock = self._clock(sysid)
        cap = max(cap_s if cap_s is not None else 10 * wall_s, wall_s)
        while True:
            done, _ = await asyncio.wait({future}, timeout=min(0.05, wall_s))
            if done:
                return future.result()
            now = time.monotonic()
            waited = now - start_wall
            advanced = self._clock(sysid) - start_clock
            state = self.vehicles.get(sysid)
            silent = state is None or now - state.last_seen >= wall_s
            if waited >= cap or (waited >= wall_s and (advanced >= vehicle_s or silent)):
                raise TimeoutError

    def _clock(self, sysid: int) -> float:
        state = self.vehicles.get(sysid)
        return state.time_s if state is not None else 0.0

    def _resolve_waiters(self, sysid: int, msg: mavlink2.MAVLink_message) -> None:
        for want, predicate, future in self._waiters:
            if want == sysid and not future.done() and predicate(msg):
                future.set_result(msg)

    def _heartbeat(self, state: VehicleState, msg: mavlink2.MAVLink_message) -> None:
        state.heartbeats += 1
        state.autopilot = msg.autopilot
        state.armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        state.mode, state.native_mode = state.adapter.modes(msg)

    def _local_position(self, state: VehicleState, msg: mavlink2.MAVLink_message) -> None:
        state.position = ned_to_enu((msg.x, msg.y, msg.z))
        state.velocity = ned_to_enu((msg.vx, msg.vy, msg.vz))
        state.note_clock(time.monotonic(), msg.time_boot_ms / 1000.0)
        for event in self._position_events:
            event.set()

    def _global_position(self, state: VehicleState, msg: mavlink2.MAVLink_message) -> None:
        state.lat_deg = msg.lat / 1e7
        state.lon_deg = msg.lon / 1e7
        state.home_amsl_m = (msg.alt - msg.relative_alt) / 1000.0

    def _attitude(self, state: VehicleState, msg: mavlink2.MAVLink_message) -> None:
        state.attitude = (msg.roll, msg.pitch, msg.yaw)
        state.body_rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)

    def _sys_status(self, state: VehicleState, msg: mavlink2.MAVLink_message) -> None:
        state.battery_pct = msg.battery_remaining if msg.battery_remaining >= 0 else None
