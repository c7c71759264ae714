"""Telemetry: MAVLink messages built from a vehicle, streamed at rates in sim time."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from sitl.copter import Mode
from sitl.frames import (
    Home,
    enu_to_geodetic,
    enu_to_ned,
    flu_to_frd,
    rot_enu_flu_to_euler_ned_frd,
    yaw_enu_to_ned,
)
from sitl.vehicle import SimVehicle

logger = logging.getLogger(__name__)


DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
}
"""Streams on at start-up [Hz of sim time]."""

_SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x8000 | 0x200000
"""SYS_STATUS sensor bits: gyro, accel, mag, baro, GPS, motor outputs, AHRS."""
_HEALTHY = _SENSORS | mavlink2.MAV_SYS_STATUS_GEOFENCE
"""Health bits: as ArduPilot does, an absent fence reports healthy (no 'fence breach' in GCSs)."""

_CAPABILITIES = (
    mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)


class Telemetry:
    """Message builders and stream scheduler for one vehicle.

    Args:
        vehicle: The vehicle to report.
        home: Geodetic origin of the fleet's shared local frame.
        mav: The vehicle's MAVLink codec (for the generated encoders).
    """

    def __init__(self, vehicle: SimVehicle, home: Home, mav: mavlink2.MAVLink) -> None:
        self.vehicle = vehicle
        self.home = home
        self.mav = mav
        self.builders: dict[int, Callable[[int], Message]] = {
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            mavlink2.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            mavlink2.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        self._interval: dict[int, float] = {}
        self._next: dict[int, float] = {}
        self._earliest = 0.0
        for msg_id, hz in DEFAULT_RATES_HZ.items():
            self.set_interval(msg_id, 1.0 / hz, now=0.0)

    def set_interval(self, msg_id: int, interval_s: float | None, now: float) -> bool:
        """Stream `msg_id` every `interval_s` [s sim]; None stops it. False if unknown."""
        if msg_id not in self.builders:
            return False
        if interval_s is None or interval_s <= 0.0:
            self._interval.pop(msg_id, None)
            self._next.pop(msg_id, None)
        else:
            self._interval[msg_id] = interval_s
            self._next[msg_id] = now
        self._earliest = min(self._next.values(), default=float("inf"))
        return True

    def default_interval(self, msg_id: int) -> float | None:
        """The start-up interval of `msg_id` [s], None if it is not streamed by default."""
        hz = DEFAULT_RATES_HZ.get(msg_id)
        return None if hz is None else 1.0 / hz

    def interval(self, msg_id: int) -> float | None:
        """Present interval of `msg_id` [s], None when not streamed."""
        return self._interval.get(msg_id)

    def due(self, now: float) -> list[Message]:
        """Messages whose time has come at sim time `now` [s]."""
        out: list[Message] = []
        if now + 1e-9 < self._earliest:
            return out
        boot_ms = int(now * 1000.0)
        for msg_id, t in self._next.items():
            if now + 1e-9 < t:
                continue
            interval = self._interval[msg_id]
            nxt = t + interval
            self._next[msg_id] = nxt if nxt > now else now + interval
            out.append(self.builders[msg_id](boot_ms))
        self._earliest = min(self._next.values(), default=float("inf"))
        return out

    def build(self, msg_id: int, time_boot_ms: int) -> Message | None:
        """One message of type `msg_id` now, or None if this vehicle cannot build it."""
        builder = self.builders.get(msg_id)
        return None if builder is None else builder(time_boot_ms)

    def heartbeat(self, _boot_ms: int = 0) -> Message:
        """HEARTBEAT as ArduCopter sends it."""
        c = self.vehicle.copter
        base = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
        if c.armed:
            base |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        if c.mode is Mode.GUIDED:
            base |= mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mavlink2.MAV_STATE_ACTIVE if c.armed else mavlink2.MAV_STATE_STANDBY
        return self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            base, int(c.mode), status,
        )  # fmt: skip

    def sys_status(self, _boot_ms: int = 0) -> Message:
        """SYS_STATUS with the battery."""
        b = self.vehicle.battery
        return self.mav.sys_status_encode(
            _SENSORS, _SENSORS, _HEALTHY, 0,
            int(b.voltage_v * 1000.0), int(b.current_a * 100.0), int(round(b.remaining * 100.0)),
            0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def attitude(self, boot_ms: int) -> Message:
        """ATTITUDE: Euler angles of the FRD body in NED, FRD body rates."""
        s = self.vehicle.state
        roll, pitch, yaw = rot_enu_flu_to_euler_ned_frd(s.rot)
        p, q, r = flu_to_frd(s.p, s.q, s.r)
        return self.mav.attitude_encode(boot_ms, roll, pitch, yaw, p, q, r)

    def local_position_ned(self, boot_ms: int) -> Message:
        """LOCAL_POSITION_NED in the fleet's shared frame (origin: home)."""
        s = self.vehicle.state
        x, y, z = enu_to_ned(s.x, s.y, s.z)
        vx, vy, vz = enu_to_ned(s.vx, s.vy, s.vz)
        return self.mav.local_position_ned_encode(boot_ms, x, y, z, vx, vy, vz)

    def global_position_int(self, boot_ms: int) -> Message:
        """GLOBAL_POSITION_INT: 1e7 deg, mm AMSL and above home, cm/s NED, cdeg."""
        s = self.vehicle.state
        lat, lon, alt = enu_to_geodetic(s.x, s.y, s.z, self.home)
        vx, vy, vz = enu_to_ned(s.vx, s.vy, s.vz)
        hdg = round(math.degrees(yaw_enu_to_ned(s.yaw)) * 100.0) % 36000
        return self.mav.global_position_int_encode(
            boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
            round(s.z * 1000.0), _cm(vx), _cm(vy), _cm(vz), hdg,
        )  # fmt: skip

    def extended_sys_state(self, _boot_ms: int = 0) -> Message:
        """EXTENDED_SYS_STATE with the landed state."""
        landed = int(self.vehicle.copter.landed)
        return self.mav.extended_sys_state_encode(mavlink2.MAV_VTOL_STATE_UNDEFINED, landed)

    def vfr_hud(self, _boot_ms: int = 0) -> Message:
        """VFR_HUD: speeds, heading, throttle and altitude."""
        s = self.vehicle.state
        speed = math.hypot(s.vx, s.vy)
        hdg = round(math.degrees(yaw_enu_to_ned(s.yaw))) % 360
        throttle = min(100, round(100.0 * self.vehicle.thrust_ratio / 2.0))
        return self.mav.vfr_hud_encode(speed, speed, hdg, throttle, self.home.alt_m + s.z, s.vz)

    def home_position(self, _boot_ms: int = 0) -> Message:
        """HOME_POSITION: this vehicle's spawn point, where RTL returns."""
        x, y, z = self.vehicle.spawn_enu
        lat, lon, alt = enu_to_geodetic(x, y, z, self.home)
        n, e, d = enu_to_ned(x, y, z)
        return self.mav.home_position_encode(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0), n, e, d,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        )  # fmt: skip

    def autopilot_version(self, _boot_ms: int = 0) -> Message:
        """AUTOPILOT_VERSION announcing MAVLink 2 and the set-point messages."""
        version = (4 << 24) | (5 << 16) | (0 << 8) | 255
        return self.mav.autopilot_version_encode(
            _CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.vehicle.sysid,
        )  # fmt: skip


def _cm(v: float) -> int:
    return max(-32768, min(32767, round(v * 100.0)))
