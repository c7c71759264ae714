"""MAV_CMD handling for COMMAND_LONG and COMMAND_INT, one handler per command."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.copter import Mode, Result
from sitl.telemetry import Telemetry
from sitl.vehicle import SimVehicle

logger = logging.getLogger(__name__)

FORCE_MAGIC = 21196
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces arming or disarming."""


@dataclass(frozen=True)
class Command:
    """A command's number and its seven parameters (COMMAND_INT x/y as given)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]


Send = Callable[[mavlink2.MAVLink_message], None]


class CommandHandler:
    """Executes MAV_CMDs against one vehicle and returns a MAV_RESULT.

    Messages a command asks for (REQUEST_MESSAGE and friends) are queued in
    `replies` and sent after the COMMAND_ACK, as ArduPilot orders them.

    Args:
        vehicle: The vehicle commanded.
        telemetry: Its telemetry (streams and one-off messages).
        now: Returns the present sim time [s].
    """

    def __init__(self, vehicle: SimVehicle, telemetry: Telemetry, now: Callable[[], float]):
        self.vehicle = vehicle
        self.telemetry = telemetry
        self.now = now
        self.replies: list[mavlink2.MAVLink_message] = []
        self.table: dict[int, Callable[[Command], Result]] = {
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink2.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            mavlink2.MAV_CMD_NAV_LAND: lambda _c: self._mode(Mode.LAND),
            mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda _c: self._mode(Mode.RTL),
            mavlink2.MAV_CMD_DO_SET_MODE: self._set_mode,
            mavlink2.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink2.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda _c: self._request(
                mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            mavlink2.MAV_CMD_GET_HOME_POSITION: lambda _c: self._request(
                mavlink2.MAVLINK_MSG_ID_HOME_POSITION
            ),
        }

    def execute(self, cmd: Command) -> Result:
        """Run `cmd`; unknown commands are UNSUPPORTED."""
        handler = self.table.get(cmd.command)
        if handler is None:
            logger.debug("sysid %d: unsupported command %d", self.vehicle.sysid, cmd.command)
            return Result.UNSUPPORTED
        result = handler(cmd)
        logger.debug("sysid %d: command %d -> %s", self.vehicle.sysid, cmd.command, result.name)
        return result

    def _arm_disarm(self, cmd: Command) -> Result:
        force = round(cmd.params[1]) == FORCE_MAGIC
        copter = self.vehicle.copter
        if cmd.params[0] >= 0.5:
            return copter.arm(force=force)
        return copter.disarm(force=force)

    def _takeoff(self, cmd: Command) -> Result:
        return self.vehicle.copter.takeoff(cmd.params[6], self.vehicle.state)

    def _mode(self, mode: Mode) -> Result:
        return self.vehicle.copter.set_mode(mode, self.vehicle.state)

    def _set_mode(self, cmd: Command) -> Result:
        if not int(cmd.params[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result.UNSUPPORTED
        return self.vehicle.copter.set_mode(int(cmd.params[1]), self.vehicle.state)

    def _change_speed(self, cmd: Command) -> Result:
        speed = cmd.params[1]
        if not math.isfinite(speed) or speed <= 0.0:
            return Result.DENIED
        self.vehicle.params.set("WPNAV_SPEED", speed * 100.0)
        return Result.ACCEPTED

    def _set_message_interval(self, cmd: Command) -> Result:
        msg_id, interval_us = int(cmd.params[0]), cmd.params[1]
        if interval_us < -0.5:
            interval: float | None = None
        elif interval_us < 0.5:
            interval = self.telemetry.default_interval(msg_id)
        else:
            interval = interval_us * 1e-6
        ok = self.telemetry.set_interval(msg_id, interval, self.now())
        return Result.ACCEPTED if ok else Result.DENIED

    def _request_message(self, cmd: Command) -> Result:
        return self._request(int(cmd.params[0]))

    def _request(self, msg_id: int) -> Result:
        msg = self.telemetry.build(msg_id, int(self.now() * 1000.0))
        if msg is None:
            return Result.DENIED
        self.replies.append(msg)
        return Result.ACCEPTED
