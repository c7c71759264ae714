"""MAV_CMD handling for COMMAND_LONG and COMMAND_INT, one handler per command.

Every command gets an answer: a handler's result, UNSUPPORTED for commands
that are not emulated, and FAILED if a handler raises. Results follow
ArduCopter's (a refused arm, mode change or take-off is FAILED, an invalid
parameter DENIED), and a refusal also queues a STATUSTEXT saying why.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.autopilot import Vec3
from sitl.copter import Mode, Result, Severity
from sitl.frames import Home, geodetic_to_enu, wrap_pi, yaw_enu_to_ned, yaw_ned_to_enu
from sitl.telemetry import Telemetry
from sitl.vehicle import SimVehicle

logger = logging.getLogger(__name__)

FORCE_MAGIC = 21196
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces arming or disarming."""

_RELATIVE_FRAMES = {
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}  # fmt: skip
_TERRAIN_FRAMES = {mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
_ABSOLUTE_FRAMES = {mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT}


@dataclass(frozen=True)
class Command:
    """A command's number and its seven parameters.

    For COMMAND_INT, params 5 and 6 are x and y as sent (1e7 deg for global
    frames) and `frame` is its coordinate frame; for COMMAND_LONG `frame` is None.
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None


class CommandHandler:
    """Executes MAV_CMDs against one vehicle and returns a MAV_RESULT.

    Messages a command asks for (REQUEST_MESSAGE and friends) are queued in
    `replies` and sent after the COMMAND_ACK, as ArduPilot orders them.

    Args:
        vehicle: The vehicle commanded.
        telemetry: Its telemetry (streams and one-off messages).
        origin: Geodetic origin of the shared local frame.
        now: Returns the present sim time [s].
    """

    def __init__(
        self, vehicle: SimVehicle, telemetry: Telemetry, origin: Home, now: Callable[[], float]
    ) -> None:
        self.vehicle = vehicle
        self.telemetry = telemetry
        self.origin = origin
        self.now = now
        self.replies: list[mavlink2.MAVLink_message] = []
        c = mavlink2
        self.table: dict[int, Callable[[Command], Result]] = {
            c.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            c.MAV_CMD_NAV_TAKEOFF: lambda cmd: self.vehicle.copter.takeoff(cmd.params[6]),
            c.MAV_CMD_NAV_LAND: lambda _c: self._mode(Mode.LAND),
            c.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda _c: self._mode(Mode.RTL),
            c.MAV_CMD_NAV_LOITER_UNLIM: lambda _c: self._mode(Mode.LOITER),
            c.MAV_CMD_DO_SET_MODE: self._set_mode,
            c.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            c.MAV_CMD_DO_SET_HOME: self._set_home,
            c.MAV_CMD_DO_REPOSITION: self._reposition,
            c.MAV_CMD_CONDITION_YAW: self._condition_yaw,
            c.MAV_CMD_DO_FENCE_ENABLE: self._fence_enable,
            c.MAV_CMD_MISSION_START: self._mission_start,
            c.MAV_CMD_DO_SET_MISSION_CURRENT: self._set_mission_current,
            c.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            c.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            c.MAV_CMD_REQUEST_MESSAGE: lambda cmd: self._request(int(cmd.params[0])),
            c.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: lambda _c: self._request(
                c.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            ),
            c.MAV_CMD_GET_HOME_POSITION: lambda _c: self._request(c.MAVLINK_MSG_ID_HOME_POSITION),
        }

    def execute(self, cmd: Command) -> Result:
        """Run `cmd`; unknown commands are UNSUPPORTED, a handler that raises FAILED."""
        handler = self.table.get(cmd.command)
        if handler is None:
            logger.debug("sysid %d: unsupported command %d", self.vehicle.sysid, cmd.command)
            return Result.UNSUPPORTED
        try:
            result = handler(cmd)
        except Exception:  # a bad request must be answered, never crash the vehicle
            logger.debug("sysid %d: command %d failed", self.vehicle.sysid, cmd.command,
                         exc_info=True)  # fmt: skip
            return Result.FAILED
        logger.debug("sysid %d: command %d -> %s", self.vehicle.sysid, cmd.command, result.name)
        return result

    def location(self, cmd: Command, absolute_long: bool) -> Vec3 | None:
        """The command's lat/lon/alt as a point [m; ENU], None if it is not valid.

        Latitude and longitude both zero mean "here", as ArduPilot reads them.
        COMMAND_LONG altitudes are above home unless `absolute_long` (AMSL).
        """
        p, state = cmd.params, self.vehicle.state
        scale = 1e-7 if cmd.frame is not None else 1.0
        lat, lon, alt = p[4] * scale, p[5] * scale, p[6]
        if not all(math.isfinite(v) for v in (lat, lon)) or abs(lat) > 90 or abs(lon) > 180:
            return None
        frame = cmd.frame
        if frame is None:
            frame = (
                mavlink2.MAV_FRAME_GLOBAL
                if absolute_long
                else mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT
            )
        if not math.isfinite(alt):
            up = state.z
        elif frame in _ABSOLUTE_FRAMES:
            up = alt - self.origin.alt_m
        elif frame in _TERRAIN_FRAMES:
            up = alt
        elif frame in _RELATIVE_FRAMES:
            up = self.vehicle.copter.home_enu[2] + alt
        else:
            return None
        if lat == 0.0 and lon == 0.0:
            return (state.x, state.y, up)
        x, y, _ = geodetic_to_enu(lat, lon, self.origin.alt_m, self.origin)
        return (x, y, up)

    def _arm_disarm(self, cmd: Command) -> Result:
        force = round(cmd.params[1]) == FORCE_MAGIC
        copter = self.vehicle.copter
        if cmd.params[0] >= 0.5:
            return copter.arm(force=force)
        return copter.disarm(force=force)

    def _mode(self, mode: Mode) -> Result:
        return self.vehicle.copter.set_mode(mode, "command")

    def _set_mode(self, cmd: Command) -> Result:
        if not int(cmd.params[0]) & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Result.DENIED
        return self.vehicle.copter.set_mode(int(cmd.params[1]), "command")

    def _change_speed(self, cmd: Command) -> Result:
        kind, speed = round(cmd.params[0]), cmd.params[1]
        if not math.isfinite(speed) or speed < 0.0 and speed != -1.0:
            return Result.DENIED
        if speed < 0.0:
            return Result.ACCEPTED
        copter = self.vehicle.copter
        if kind in (0, 1):
            cap = self.vehicle.model.limits.max_speed_xy_mps
            copter.speed_xy = min(max(speed, 0.2), cap)
            return Result.ACCEPTED
        return Result.DENIED

    def _set_home(self, cmd: Command) -> Result:
        copter = self.vehicle.copter
        if cmd.params[0] >= 0.5:
            copter.set_home(self.vehicle.state.position)
            return Result.ACCEPTED
        point = self.location(cmd, absolute_long=True)
        if point is None:
            return Result.DENIED
        copter.set_home(point)
        return Result.ACCEPTED

    def _reposition(self, cmd: Command) -> Result:
        copter = self.vehicle.copter
        change = int(cmd.params[1]) & mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
        if copter.mode is not Mode.GUIDED and not change:
            return Result.DENIED
        point = self.location(cmd, absolute_long=False)
        if point is None:
            return Result.DENIED
        if not copter.flying or not copter.armed:
            copter.say(Severity.WARNING, "Reposition: vehicle is not flying")
            return Result.FAILED
        if (
            copter.mode is not Mode.GUIDED
            and copter.set_mode(Mode.GUIDED, "reposition") != Result.ACCEPTED
        ):
            return Result.FAILED
        yaw = cmd.params[3]
        yaw_enu = yaw_ned_to_enu(math.radians(yaw)) if math.isfinite(yaw) else None
        speed = cmd.params[0]
        if math.isfinite(speed) and speed > 0.0:
            copter.speed_xy = min(speed, self.vehicle.model.limits.max_speed_xy_mps)
        return Result.ACCEPTED if copter.goto(point, yaw_enu) else Result.FAILED

    def _condition_yaw(self, cmd: Command) -> Result:
        angle, _rate, direction, relative = cmd.params[:4]
        if not math.isfinite(angle):
            return Result.DENIED
        copter = self.vehicle.copter
        if copter.mode not in (Mode.GUIDED, Mode.AUTO) or not copter.flying:
            return Result.FAILED
        heading_ned = math.radians(angle)
        if relative >= 0.5:
            sign = -1.0 if direction < 0 else 1.0
            heading_ned = yaw_enu_to_ned(self.vehicle.state.yaw) + sign * heading_ned
        copter.set_yaw(wrap_pi(yaw_ned_to_enu(heading_ned)))
        return Result.ACCEPTED

    def _fence_enable(self, cmd: Command) -> Result:
        fs = self.vehicle.copter.failsafe
        if fs is None:
            return Result.UNSUPPORTED
        value = round(cmd.params[0])
        if value not in (0, 1, 2):
            return Result.DENIED
        fs.fence_enabled = value == 1
        return Result.ACCEPTED

    def _mission_start(self, _cmd: Command) -> Result:
        copter = self.vehicle.copter
        if copter.mode is Mode.AUTO:
            return Result.ACCEPTED
        return copter.set_mode(Mode.AUTO, "mission start")

    def _set_mission_current(self, cmd: Command) -> Result:
        auto = self.vehicle.copter.auto
        if auto is None:
            return Result.UNSUPPORTED
        return Result.ACCEPTED if auto.set_current(int(cmd.params[0])) else Result.DENIED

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

    def _get_message_interval(self, cmd: Command) -> Result:
        msg_id = int(cmd.params[0])
        if not self.telemetry.knows(msg_id):
            return Result.DENIED
        interval = self.telemetry.interval(msg_id)
        us = -1 if interval is None else round(interval * 1e6)
        self.replies.append(self.telemetry.mav.message_interval_encode(msg_id, us))
        return Result.ACCEPTED

    def _request(self, msg_id: int) -> Result:
        msg = self.telemetry.build(msg_id, int(self.now() * 1000.0))
        if msg is None:
            return Result.DENIED
        self.replies.append(msg)
        return Result.ACCEPTED
