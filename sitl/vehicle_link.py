"""Glue between one vehicle and its endpoint: the inbound message table and streams."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.autopilot import Target
from sitl.commands import Command, CommandHandler
from sitl.copter import Result
from sitl.frames import (
    Home,
    enu_to_ned,
    geodetic_to_ned,
    heading_to_local_ned,
    ned_to_enu,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
    yaw_rate_ned_to_enu,
)
from sitl.mavlink_endpoint import Address, MavlinkEndpoint, Message
from sitl.params import Param, ParamTable
from sitl.telemetry import Telemetry
from sitl.vehicle import SimVehicle

logger = logging.getLogger(__name__)

_POS_IGNORE = 0b111
_VEL_IGNORE = 0b111 << 3
_YAW_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_YAW_IGNORE
_YAW_RATE_IGNORE = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
_LOCAL_FRAMES = {
    mavlink2.MAV_FRAME_LOCAL_NED,
    mavlink2.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink2.MAV_FRAME_BODY_NED,
    mavlink2.MAV_FRAME_BODY_OFFSET_NED,
}
_GLOBAL_FRAMES = {
    mavlink2.MAV_FRAME_GLOBAL_INT: False,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: True,
}
_DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: (
        mavlink2.MAVLINK_MSG_ID_SYS_STATUS, mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    mavlink2.MAV_DATA_STREAM_POSITION: (
        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    ),
    mavlink2.MAV_DATA_STREAM_EXTRA1: (mavlink2.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink2.MAV_DATA_STREAM_EXTRA2: (mavlink2.MAVLINK_MSG_ID_VFR_HUD,),
}  # fmt: skip


class VehicleLink:
    """Serves one vehicle over its MAVLink endpoint.

    Args:
        vehicle: The simulated vehicle.
        endpoint: Its UDP endpoint (handlers are registered on it).
        home: Geodetic origin of the shared local frame.
        now: Returns the present sim time [s].
    """

    def __init__(
        self, vehicle: SimVehicle, endpoint: MavlinkEndpoint, home: Home, now: Callable[[], float]
    ) -> None:
        self.vehicle = vehicle
        self.endpoint = endpoint
        self.home = home
        self.now = now
        self.telemetry = Telemetry(vehicle, home, endpoint.mav)
        self.commands = CommandHandler(vehicle, self.telemetry, now)
        self.params: ParamTable = vehicle.params
        endpoint.handlers.update({
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_target_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_target_global,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
        })  # fmt: skip

    def service(self, now: float) -> None:
        """Send every telemetry message that is due at sim time `now` [s]."""
        for msg in self.telemetry.due(now):
            self.endpoint.send(msg)

    def _ack(self, command: int, result: Result, msg: Message) -> None:
        ack = self.endpoint.mav.command_ack_encode(
            command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.endpoint.send(ack)
        replies, self.commands.replies = self.commands.replies, []
        for reply in replies:
            self.endpoint.send(reply)

    def _on_command_long(self, msg: Message, _addr: Address) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)  # fmt: skip
        self._ack(msg.command, self.commands.execute(Command(msg.command, params)), msg)

    def _on_command_int(self, msg: Message, _addr: Address) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)  # fmt: skip
        self._ack(msg.command, self.commands.execute(Command(msg.command, params)), msg)

    def _on_set_mode(self, msg: Message, _addr: Address) -> None:
        if msg.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self.vehicle.copter.set_mode(msg.custom_mode, self.vehicle.state)
        else:
            result = Result.UNSUPPORTED
        self._ack(mavlink2.MAVLINK_MSG_ID_SET_MODE, result, msg)

    def _on_target_local(self, msg: Message, _addr: Address) -> None:
        frame = msg.coordinate_frame
        if frame not in _LOCAL_FRAMES:
            logger.debug("sysid %d: set-point frame %d not supported", self.vehicle.sysid, frame)
            return
        s = self.vehicle.state
        here = enu_to_ned(s.x, s.y, s.z)
        yaw = yaw_enu_to_ned(s.yaw)
        pos, vel = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
        if frame in (mavlink2.MAV_FRAME_BODY_NED, mavlink2.MAV_FRAME_BODY_OFFSET_NED):
            pos, vel = heading_to_local_ned(*pos, yaw), heading_to_local_ned(*vel, yaw)
        if frame != mavlink2.MAV_FRAME_LOCAL_NED:
            pos = (pos[0] + here[0], pos[1] + here[1], pos[2] + here[2])
        self._follow(msg, pos, vel, here)

    def _on_target_global(self, msg: Message, _addr: Address) -> None:
        relative = _GLOBAL_FRAMES.get(msg.coordinate_frame)
        if relative is None:
            return
        alt = msg.alt + (self.home.alt_m if relative else 0.0)
        pos = geodetic_to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt, self.home)
        s = self.vehicle.state
        self._follow(msg, pos, (msg.vx, msg.vy, msg.vz), enu_to_ned(s.x, s.y, s.z))

    def _follow(
        self, msg: Message, pos: tuple[float, float, float], vel: tuple[float, float, float],
        here: tuple[float, float, float],
    ) -> None:  # fmt: skip
        mask = msg.type_mask
        position = velocity = None
        if mask & _POS_IGNORE != _POS_IGNORE:
            p = [here[i] if mask & (1 << i) else pos[i] for i in range(3)]
            position = ned_to_enu(p[0], p[1], p[2])
        if mask & _VEL_IGNORE != _VEL_IGNORE:
            v = [0.0 if mask & (8 << i) else vel[i] for i in range(3)]
            velocity = ned_to_enu(v[0], v[1], v[2])
        if position is None and velocity is None:
            return
        if not all(math.isfinite(c) for c in (position or ()) + (velocity or ())):
            return
        yaw = None if mask & _YAW_IGNORE else yaw_ned_to_enu(msg.yaw)
        rate = None if mask & _YAW_RATE_IGNORE else yaw_rate_ned_to_enu(msg.yaw_rate)
        target = Target(position=position, velocity=velocity, yaw=yaw, yaw_rate=rate)
        if not self.vehicle.copter.set_guided_target(target):
            logger.debug("sysid %d: set-point ignored (not flying in GUIDED)", self.vehicle.sysid)

    def _on_request_data_stream(self, msg: Message, _addr: Address) -> None:
        ids = (
            tuple(i for group in _DATA_STREAMS.values() for i in group)
            if msg.req_stream_id == mavlink2.MAV_DATA_STREAM_ALL
            else _DATA_STREAMS.get(msg.req_stream_id, ())
        )
        on = msg.start_stop and msg.req_message_rate > 0
        for msg_id in ids:
            interval = 1.0 / msg.req_message_rate if on else None
            self.telemetry.set_interval(msg_id, interval, self.now())

    def _param_value(self, index: int, param: Param) -> Message:
        return self.endpoint.mav.param_value_encode(
            param.name.encode(), param.value, param.param_type, len(self.params), index
        )

    def _on_param_request_list(self, _msg: Message, _addr: Address) -> None:
        for index, param in enumerate(self.params.items()):
            self.endpoint.send(self._param_value(index, param))

    def _on_param_request_read(self, msg: Message, _addr: Address) -> None:
        found = self.params.lookup(_param_id(msg.param_id), msg.param_index)
        if found is not None:
            self.endpoint.send(self._param_value(*found))

    def _on_param_set(self, msg: Message, _addr: Address) -> None:
        name = _param_id(msg.param_id)
        if self.params.set(name, msg.param_value) is None:
            return
        found = self.params.lookup(name)
        if found is not None:
            self.endpoint.send(self._param_value(*found))

    def _on_mission_request_list(self, msg: Message, _addr: Address) -> None:
        count = self.endpoint.mav.mission_count_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type
        )
        self.endpoint.send(count)


def _param_id(raw: str | bytes) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else raw
    return text.rstrip("\x00")
