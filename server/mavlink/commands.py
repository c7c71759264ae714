"""Commands to vehicles: COMMAND_LONG with ACK, retries and a bounded wait; setpoints."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missions.frames import enu_to_ned
from server.mavlink.link import MavlinkLink
from server.mavlink.vehicles import MODE_NUMBERS, VehicleRegistry, VehicleState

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

    async def set_mode(self, sysid: int, mode: str) -> None:
        """Switch to an ArduCopter mode by name (e.g. ``GUIDED``)."""
        await self.command(
            sysid,
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            MODE_NUMBERS[mode],
            goal=lambda s: s.mode == mode,
        )

    async def arm(self, sysid: int) -> None:
        await self.command(sysid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1, goal=lambda s: s.armed)

    async def takeoff(self, sysid: int, altitude_m: float) -> None:
        """Take off to ``altitude_m`` above home."""
        await self.command(
            sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m, goal=climbing
        )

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
