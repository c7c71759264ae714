"""Commands to vehicles: COMMAND_LONG with ACK, retries and a bounded wait; setpoints."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missions.frames import enu_to_ned
from server.autopilots import Autopilot, adapter_for
from server.mavlink.link import MavlinkLink
from server.mavlink.vehicles import VehicleRegistry, VehicleState

log = logging.getLogger(__name__)

# Velocity only: ignore position, acceleration, yaw and yaw rate.
VELOCITY_MASK = (
    mavlink2.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
)


class CommandError(RuntimeError):
    """A vehicle refused a command or never answered it."""


Goal = Callable[[VehicleState], bool]
"""Whether a vehicle's telemetry shows the state a command was meant to reach."""

PRIME_S = 1.0
"""Vehicle seconds of set-points streamed before asking PX4 for OFFBOARD."""
PRIME_CAP_S = 3.0
"""Longest wall wait for those vehicle seconds (a vehicle whose clock stands still) [s]."""
STREAM_PERIOD_S = 0.02
"""Wall seconds between the hold set-points of that stream (above 2 Hz at any speed-up
up to 25x)."""
CLIMB_MPS = 0.2
"""Climb rate that shows a take-off under way [m/s, up]."""
AIRBORNE_M = 0.5
"""Height above home that shows a take-off under way [m]."""


def climbing(state: VehicleState) -> bool:
    """Going up, or already up: a take-off is under way.

    Judged from position telemetry alone (tens of Hz): mode and armed come with
    the heartbeat, once a second, and lag the take-off they made possible.
    """
    up = state.position is not None and state.position[2] >= AIRBORNE_M
    return up or state.velocity[2] >= CLIMB_MPS


class Commander:
    """Sends commands and setpoints to vehicles over a :class:`MavlinkLink`.

    Commands are idempotent in effect: before a retry, and when a retry is
    rejected, the vehicle's telemetry is checked for the state the command was
    meant to reach (a take-off whose ACK came late leaves the vehicle climbing,
    and a second take-off is then rejected). An ACK counts only when it comes
    from the commanded vehicle's autopilot and is addressed to this server:
    vehicles answer every peer on the link. Each ACK wait lasts ``timeout_s`` of
    wall time and ``timeout_s`` of the vehicle's clock, whichever ends later (at
    most ``cap_s`` of wall time), so a loaded vehicle or server is not retried early.
    """

    def __init__(
        self,
        link: MavlinkLink,
        registry: VehicleRegistry,
        timeout_s: float = 1.0,
        retries: int = 5,
        cap_s: float = 10.0,
    ) -> None:
        self.link = link
        self.registry = registry
        self.timeout_s = timeout_s
        self.retries = retries
        self.cap_s = cap_s

    async def command(
        self, sysid: int, command: int, *params: float, goal: Goal | None = None
    ) -> None:
        """Send COMMAND_LONG until ACCEPTED or ``goal`` is seen; raise :class:`CommandError`."""
        padded = [*params, *([0.0] * (7 - len(params)))]
        result = None
        for attempt in range(self.retries):
            if attempt and self._reached(sysid, goal):
                return
            msg = self.link.mav.command_long_encode(sysid, 1, command, attempt, *padded)
            self.link.send(sysid, msg)
            try:
                ack = await self.registry.expect(
                    sysid, self._is_ack(command), self.timeout_s, self.timeout_s, self.cap_s
                )
            except TimeoutError:
                continue
            result = ack.result
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                return
            if attempt and self._reached(sysid, goal):
                return
            if result != mavlink2.MAV_RESULT_TEMPORARILY_REJECTED:
                break
            await asyncio.sleep(self.timeout_s / 4)
        if self._reached(sysid, goal):
            return
        name = mavlink2.enums["MAV_CMD"][command].name
        why = "no answer" if result is None else mavlink2.enums["MAV_RESULT"][result].name
        raise CommandError(f"vehicle {sysid}: {name} failed ({why})")

    def _is_ack(self, command: int) -> Callable[[mavlink2.MAVLink_message], bool]:
        me = (self.link.mav.srcSystem, self.link.mav.srcComponent)
        return lambda m: (
            m.get_type() == "COMMAND_ACK"
            and m.command == command
            and (m.target_system, m.target_component) == me
        )

    def _reached(self, sysid: int, goal: Goal | None) -> bool:
        state = self.registry.vehicles.get(sysid)
        return goal is not None and state is not None and goal(state)

    def adapter(self, sysid: int) -> Autopilot:
        """The autopilot adapter of ``sysid`` (from its heartbeat)."""
        state = self.registry.vehicles.get(sysid)
        return adapter_for(state.autopilot if state is not None else None)

    async def set_mode(self, sysid: int, mode: str) -> None:
        """Put the vehicle in a role by its ArduPilot name (``GUIDED``, ``LOITER``, ...).

        A PX4 vehicle enters GUIDED (OFFBOARD) only while set-points stream: a hold
        set-point streams from before the switch until it is confirmed.
        """
        adapter = self.adapter(sysid)
        try:
            params = adapter.mode_params(mode)
        except KeyError:
            raise CommandError(f"vehicle {sysid}: {adapter.name} has no mode for {mode}") from None
        stream = None
        if mode == "GUIDED" and adapter.setpoints_before_guided:
            stream = asyncio.get_running_loop().create_task(self._hold_setpoints(sysid))
            await self._vehicle_seconds(sysid, PRIME_S)
        try:
            await self.command(
                sysid, mavlink2.MAV_CMD_DO_SET_MODE, *params, goal=lambda s: s.mode == mode
            )
        finally:
            if stream is not None:
                stream.cancel()

    async def _hold_setpoints(self, sysid: int) -> None:
        """Stream zero-velocity set-points every ``STREAM_PERIOD_S`` of wall time (until
        cancelled): what PX4 wants to see before it enters OFFBOARD."""
        while True:
            state = self.registry.vehicles.get(sysid)
            self.velocity(sysid, state.time_s if state is not None else 0.0, (0.0, 0.0, 0.0))
            await asyncio.sleep(STREAM_PERIOD_S)

    async def _vehicle_seconds(self, sysid: int, seconds: float) -> None:
        """Wait until ``seconds`` of the vehicle's clock have passed (at most PRIME_CAP_S wall)."""
        state = self.registry.vehicles.get(sysid)
        start = state.time_s if state is not None else 0.0
        loop = asyncio.get_running_loop()
        deadline = loop.time() + PRIME_CAP_S
        while loop.time() < deadline:
            state = self.registry.vehicles.get(sysid)
            if state is not None and state.time_s - start >= seconds:
                return
            await asyncio.sleep(STREAM_PERIOD_S)

    async def arm(self, sysid: int) -> None:
        await self.command(sysid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1, goal=lambda s: s.armed)

    async def takeoff(self, sysid: int, altitude_m: float) -> None:
        """Take off to ``altitude_m`` above home (PX4: to that height AMSL, in AUTO.TAKEOFF)."""
        state = self.registry.vehicles.get(sysid)
        home = state.home_amsl_m if state is not None else None
        alt = self.adapter(sysid).takeoff_param7(altitude_m, home)
        await self.command(sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt,
                           goal=climbing)  # fmt: skip

    async def land(self, sysid: int) -> None:
        await self.command(sysid, mavlink2.MAV_CMD_NAV_LAND, goal=lambda s: s.mode == "LAND")

    async def set_rate(self, sysid: int, message_id: int, hz: float) -> None:
        """Ask for ``message_id`` at ``hz`` (vehicle time)."""
        await self.command(sysid, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / hz)

    def velocity(self, sysid: int, time_s: float, velocity_enu: tuple[float, float, float]) -> None:
        """Stream one velocity setpoint [m/s; ENU], converted to local NED."""
        vn, ve, vd = enu_to_ned(velocity_enu)
        msg = self.link.mav.set_position_target_local_ned_encode(
            int(time_s * 1000) & 0xFFFFFFFF,
            sysid,
            1,
            mavlink2.MAV_FRAME_LOCAL_NED,
            VELOCITY_MASK,
            0,
            0,
            0,
            vn,
            ve,
            vd,
            0,
            0,
            0,
            0,
            0,
        )
        self.link.send(sysid, msg)

    def heartbeat(self) -> None:
        """Tell every known system the server is alive (as an onboard controller)."""
        msg = self.link.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink2.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink2.MAV_STATE_ACTIVE,
        )
        self.link.broadcast(msg)
