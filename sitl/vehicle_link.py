"""Glue between one vehicle and its endpoint: the inbound message table and streams.

Answers go to the peer that asked (COMMAND_ACK, PARAM_VALUE of a list or
read, mission transfers, FTP NAKs); what every ground station should know
(telemetry, STATUSTEXT, a changed parameter) goes to every peer.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl import geofence, setpoints
from sitl.auto import AutoMission
from sitl.commands import Command, CommandHandler
from sitl.copter import Mode, Result
from sitl.frames import Home, enu_to_geodetic
from sitl.ftp import nak_payload
from sitl.mavlink_endpoint import Address, MavlinkEndpoint, Message
from sitl.mission import MissionItem, MissionStore
from sitl.mission_protocol import MissionProtocol
from sitl.params import Param, ParamTable
from sitl.rally import rally_points
from sitl.statustext import StatusText
from sitl.telemetry import Telemetry
from sitl.vehicle import SimVehicle

logger = logging.getLogger(__name__)

M = mavlink2
_DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    ),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
}  # fmt: skip
"""ArduCopter's stream groups (SRn_ parameters) for REQUEST_DATA_STREAM."""
PARAM_RATE_HZ = 2000.0
"""PARAM_VALUEs per wall second of a list download, so no client's socket overflows."""
PARAM_BURST = 50
"""Most PARAM_VALUEs sent at once."""


class VehicleLink:
    """Serves one vehicle over its MAVLink endpoint, as ArduCopter does.

    `sitl.px4.Px4Link` serves the PX4 flavour on top of the same vehicle.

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
        self.telemetry.link_stats = endpoint.stats
        self.commands = CommandHandler(vehicle, self.telemetry, home, now)
        self.statustext = StatusText(endpoint.mav)
        self.params: ParamTable = vehicle.params
        self.missions = self.mission_store()
        self.auto = AutoMission(self.missions, home)
        vehicle.copter.auto = self.auto
        self.mission_protocol = MissionProtocol(
            self.missions, endpoint.mav, endpoint.send_to, self._home_item, self._mission_changed
        )
        self._param_queue: list[tuple[Address, int]] = []
        self._param_sent_at = 0.0
        endpoint.handlers.update(self.mission_protocol.handlers)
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
            "MISSION_ITEM_INT": self._on_mission_item_int,
            "MISSION_SET_CURRENT": self._on_mission_set_current,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "HEARTBEAT": self._on_heartbeat,
        })  # fmt: skip

    mission_offset = 0
    """Internal mission index of the protocol's item 0 (1 where item 0 is not home: PX4)."""
    reached_text = True
    """Say "Reached command #N" with each item reached (ArduCopter does, PX4 does not)."""

    def mission_store(self) -> MissionStore:
        """The vehicle's mission lists (ArduPilot's: mission item 0 is home)."""
        return MissionStore()

    def service(self, now: float) -> None:
        """Send queued STATUSTEXTs and every telemetry message due at sim time `now` [s]."""
        self.endpoint.new_step()
        if self.vehicle.copter.texts:
            self.service_texts()
        self.mission_protocol.service()
        if self._param_queue:
            self._service_params()
        if self.auto.reached:
            reached, self.auto.reached = self.auto.reached, []
            for index in reached:
                seq = index - self.mission_offset
                self.endpoint.send(self.endpoint.mav.mission_item_reached_encode(seq))
                if not self.reached_text:
                    continue
                for m in self.statustext.encode(M.MAV_SEVERITY_INFO, f"Reached command #{seq}"):
                    self.endpoint.send(m)  # as ArduCopter's mission callback says it
        for msg in self.telemetry.due(now):
            self.endpoint.send(msg)

    def _ack(self, command: int, result: Result, msg: Message, addr: Address) -> None:
        ack = self.endpoint.mav.command_ack_encode(
            command, int(result), 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        self.endpoint.send_to(ack, addr)
        replies, self.commands.replies = self.commands.replies, []
        for reply in replies:
            self.endpoint.send_to(reply, addr)
        self.service_texts()

    def service_texts(self) -> None:
        """Send STATUSTEXTs queued by a command right away, after its ACK."""
        texts = self.vehicle.copter.texts
        self.vehicle.copter.texts = []
        for severity, text in texts:
            for m in self.statustext.encode(int(severity), text):
                self.endpoint.send(m)

    def _on_command_long(self, msg: Message, addr: Address) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7)  # fmt: skip
        self._ack(msg.command, self.commands.execute(Command(msg.command, params)), msg, addr)

    def _on_command_int(self, msg: Message, addr: Address) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)  # fmt: skip
        cmd = Command(msg.command, params, msg.frame)
        self._ack(msg.command, self.commands.execute(cmd), msg, addr)

    def _on_set_mode(self, msg: Message, addr: Address) -> None:
        if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = self.vehicle.copter.set_mode(msg.custom_mode, "SET_MODE")
        else:
            result = Result.DENIED
        self._ack(M.MAVLINK_MSG_ID_SET_MODE, result, msg, addr)

    def _on_target_local(self, msg: Message, _addr: Address) -> None:
        self._follow(setpoints.local_target(msg, self.vehicle.state))

    def _on_target_global(self, msg: Message, _addr: Address) -> None:
        home_z = self.vehicle.copter.home_enu[2]
        self._follow(setpoints.global_target(msg, self.vehicle.state, self.home, home_z))

    def _follow(self, target: setpoints.Target | None) -> None:
        if target is None:
            return
        if not self.vehicle.copter.set_guided_target(target):
            logger.debug("sysid %d: set-point ignored (not flying in GUIDED)", self.vehicle.sysid)

    def _on_request_data_stream(self, msg: Message, _addr: Address) -> None:
        ids = (
            tuple(i for group in _DATA_STREAMS.values() for i in group)
            if msg.req_stream_id == M.MAV_DATA_STREAM_ALL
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

    def _on_param_request_list(self, _msg: Message, addr: Address) -> None:
        self._param_queue = [(addr, i) for i in range(len(self.params))] + [
            entry for entry in self._param_queue if entry[0] != addr
        ]
        self._param_sent_at = time.monotonic()
        self._send_params(PARAM_BURST)

    def _send_params(self, budget: int) -> None:
        """Send up to `budget` queued PARAM_VALUEs of a list download."""
        queue, items = self._param_queue, self.params.items()
        for addr, index in queue[:budget]:
            self.endpoint.send_to(self._param_value(index, items[index]), addr)
        del queue[:budget]

    def _service_params(self) -> None:
        now = time.monotonic()
        budget = min(int((now - self._param_sent_at) * PARAM_RATE_HZ), PARAM_BURST)
        if budget > 0:
            self._param_sent_at = now
            self._send_params(budget)

    def _on_param_request_read(self, msg: Message, addr: Address) -> None:
        found = self.params.lookup(_param_id(msg.param_id), msg.param_index)
        if found is not None:
            self.endpoint.send_to(self._param_value(*found), addr)

    def _on_param_set(self, msg: Message, _addr: Address) -> None:
        name = _param_id(msg.param_id)
        if self.params.set(name, msg.param_value) is None:
            return
        found = self.params.lookup(name)
        if found is not None:
            self.endpoint.send(self._param_value(*found))

    def _on_mission_item_int(self, msg: Message, addr: Address) -> None:
        if msg.current not in (2, 3):
            self.mission_protocol.on_item(msg, addr)
            return
        result = self._guided_item(msg)
        ack = self.endpoint.mav.mission_ack_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), result, msg.mission_type
        )
        self.endpoint.send_to(ack, addr)
        self.service_texts()

    def _on_mission_set_current(self, msg: Message, addr: Address) -> None:
        if self.auto.set_current(msg.seq + self.mission_offset):
            current = self.telemetry.build(M.MAVLINK_MSG_ID_MISSION_CURRENT, 0)
            if current is not None:
                self.endpoint.send(current)
        else:
            ack = self.endpoint.mav.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_INVALID_SEQUENCE,
                M.MAV_MISSION_TYPE_MISSION,
            )  # fmt: skip
            self.endpoint.send_to(ack, addr)

    def _home_item(self) -> MissionItem:
        x, y, z = self.vehicle.copter.home_enu
        lat, lon, alt = enu_to_geodetic(x, y, z, self.home)
        return MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0,
                           0.0, round(lat * 1e7), round(lon * 1e7), alt)  # fmt: skip

    def _mission_changed(self, mission_type: int) -> None:
        logger.debug("sysid %d: mission list %d changed", self.vehicle.sysid, mission_type)
        copter = self.vehicle.copter
        fs = copter.failsafe
        if fs is not None and mission_type in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_ALL):
            fence = self.missions.items(M.MAV_MISSION_TYPE_FENCE)
            fs.fence_shapes = geofence.shapes(fence, self.home)
        if mission_type in (M.MAV_MISSION_TYPE_RALLY, M.MAV_MISSION_TYPE_ALL):
            copter.rally_points = rally_points(self.missions.items(M.MAV_MISSION_TYPE_RALLY),
                                               self.home)  # fmt: skip
            self.vehicle.params.set("RALLY_TOTAL", len(copter.rally_points), persist=False)

    def _guided_item(self, msg: Message) -> int:
        """current = 2: fly there in GUIDED; current = 3: change altitude only (ArduPilot)."""
        copter = self.vehicle.copter
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                  msg.z)  # fmt: skip
        point = self.commands.location(Command(msg.command, params, msg.frame), False)
        if point is None:
            return M.MAV_MISSION_INVALID
        if msg.current == 3:
            s = self.vehicle.state
            target = copter.guided_target
            base = target.position if target is not None and target.position else s.position
            point = (base[0], base[1], point[2])
        if copter.mode is not Mode.GUIDED or not copter.goto(point):
            return M.MAV_MISSION_ERROR
        return M.MAV_MISSION_ACCEPTED

    def _on_heartbeat(self, msg: Message, _addr: Address) -> None:
        fs = self.vehicle.copter.failsafe
        if fs is not None:
            fs.heartbeat(msg.get_srcSystem(), self.params["SYSID_MYGCS"], self.now())

    def _on_ftp(self, msg: Message, addr: Address) -> None:
        if msg.target_system not in (0, self.vehicle.sysid):
            return
        payload = nak_payload(msg.payload)
        if payload is None:
            return
        reply = self.endpoint.mav.file_transfer_protocol_encode(
            0, msg.get_srcSystem(), msg.get_srcComponent(), payload
        )
        self.endpoint.send_to(reply, addr)


def _param_id(raw: str | bytes) -> str:
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else raw
    return text.rstrip("\x00")
