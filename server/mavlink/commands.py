"""Commands to vehicles: COMMAND_LONG with ACK, retries and a bounded wait; setpoints."""

from __future__ import annotations

import asyncio
import logging

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missions.frames import enu_to_ned
from server.mavlink.link import MavlinkLink
from server.mavlink.vehicles import MODE_NUMBERS, VehicleRegistry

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


class Commander:
    """Sends commands and setpoints to vehicles over a :class:`MavlinkLink`."""

    def __init__(
        self, link: MavlinkLink, registry: VehicleRegistry, timeout_s: float = 1.0, retries: int = 5
    ) -> None:
        self.link = link
        self.registry = registry
        self.timeout_s = timeout_s
        self.retries = retries

    async def command(self, sysid: int, command: int, *params: float) -> None:
        """Send COMMAND_LONG until ACCEPTED; raise :class:`CommandError` otherwise."""
        padded = [*params, *([0.0] * (7 - len(params)))]
        result = None
        for attempt in range(self.retries):
            msg = self.link.mav.command_long_encode(sysid, 1, command, attempt, *padded)
            self.link.send(sysid, msg)
            try:
                ack = await self.registry.expect(
                    sysid,
                    lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                    self.timeout_s,
                )
            except TimeoutError:
                continue
            result = ack.result
            if result == mavlink2.MAV_RESULT_ACCEPTED:
                return
            if result != mavlink2.MAV_RESULT_TEMPORARILY_REJECTED:
                break
            await asyncio.sleep(self.timeout_s / 4)
        name = mavlink2.enums["MAV_CMD"][command].name
        why = "no answer" if result is None else mavlink2.enums["MAV_RESULT"][result].name
        raise CommandError(f"vehicle {sysid}: {name} failed ({why})")

    async def set_mode(self, sysid: int, mode: str) -> None:
        """Switch to an ArduCopter mode by name (e.g. ``GUIDED``)."""
        await self.command(
            sysid,
            mavlink2.MAV_CMD_DO_SET_MODE,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            MODE_NUMBERS[mode],
        )

    async def arm(self, sysid: int) -> None:
        await self.command(sysid, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def takeoff(self, sysid: int, altitude_m: float) -> None:
        """Take off to ``altitude_m`` above home."""
        await self.command(sysid, mavlink2.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    async def land(self, sysid: int) -> None:
        await self.command(sysid, mavlink2.MAV_CMD_NAV_LAND)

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
