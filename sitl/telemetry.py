"""Telemetry: MAVLink messages built from a vehicle, streamed at rates in sim time."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from sitl.autopilot import Target, Vec3
from sitl.copter import LandedState, Mode
from sitl.frames import (
    Home,
    enu_to_geodetic,
    enu_to_ned,
    flu_to_frd,
    rot_enu_flu_to_euler_ned_frd,
    yaw_enu_to_ned,
    yaw_rate_enu_to_ned,
)
from sitl.mavlink_endpoint import LinkStats
from sitl.vehicle import SimVehicle

logger = logging.getLogger(__name__)

M = mavlink2
DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 2.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: 2.0,
}
"""Streams on at start-up [Hz of sim time]; the position targets only while one is flown."""

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
)  # fmt: skip
"""SYS_STATUS sensors present, as ArduCopter SITL reports them."""

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
"""What this vehicle really implements (no FTP, no terrain, no flight termination)."""

FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL
"""Reported as ArduCopter 4.5.7 official, the behaviour emulated."""


class Telemetry:
    """Message builders and stream scheduler for one vehicle.

    A builder may return None when it has nothing to say (no guided target to
    echo); the stream then skips that slot.

    Args:
        vehicle: The vehicle to report.
        home: Geodetic origin of the fleet's shared local frame.
        mav: The vehicle's MAVLink codec (for the generated encoders).
        epoch_s: UNIX time that sim time 0 stands for (SYSTEM_TIME) [s].
    """

    def __init__(
        self, vehicle: SimVehicle, home: Home, mav: mavlink2.MAVLink, epoch_s: float | None = None
    ) -> None:
        self.vehicle = vehicle
        self.home = home
        self.mav = mav
        self.epoch_s = time.time() if epoch_s is None else epoch_s
        self.link_stats: LinkStats | None = None
        """The endpoint's counters, reported in SYS_STATUS (set by the link)."""
        self.builders: dict[int, Callable[[int], Message | None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self.mission_current,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self.position_target_global_int,
        }
        self._interval: dict[int, float] = {}
        self._next: dict[int, float] = {}
        self._earliest = 0.0
        for msg_id, hz in DEFAULT_RATES_HZ.items():
            self.set_interval(msg_id, 1.0 / hz, now=0.0)

    def knows(self, msg_id: int) -> bool:
        """True if this vehicle can build message `msg_id`."""
        return msg_id in self.builders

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
            msg = self.builders[msg_id](boot_ms)
            if msg is not None:
                out.append(msg)
        self._earliest = min(self._next.values(), default=float("inf"))
        return out

    def build(self, msg_id: int, time_boot_ms: int) -> Message | None:
        """One message of type `msg_id` now, or None if this vehicle cannot build it."""
        builder = self.builders.get(msg_id)
        return None if builder is None else builder(time_boot_ms)

    def system_status(self) -> int:
        """MAV_STATE as ArduCopter reports it."""
        c = self.vehicle.copter
        fs = c.failsafe
        if c.crashed or (fs is not None and fs.emergency):
            return M.MAV_STATE_EMERGENCY
        if fs is not None and fs.any_active:
            return M.MAV_STATE_CRITICAL
        if c.booting:
            return M.MAV_STATE_BOOT
        if c.landed is LandedState.ON_GROUND:
            return M.MAV_STATE_STANDBY
        return M.MAV_STATE_ACTIVE

    def heartbeat(self, _boot_ms: int = 0) -> Message:
        """HEARTBEAT as ArduCopter sends it."""
        c = self.vehicle.copter
        base = (
            M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        )  # fmt: skip
        if c.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if c.mode not in (Mode.STABILIZE, Mode.ALT_HOLD):
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        return self.mav.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(c.mode),
            self.system_status(),
        )  # fmt: skip

    def sys_status(self, _boot_ms: int = 0) -> Message:
        """SYS_STATUS: sensors (pre-arm bit included), battery, inbound drops and errors.

        drop_rate_comm is the share of datagrams dropped by the per-peer budget
        [0.01 %], errors_comm the malformed datagrams, both since start.
        """
        c, b = self.vehicle.copter, self.vehicle.battery
        present = enabled = _SENSORS
        healthy = _SENSORS
        fs = c.failsafe
        if fs is not None:
            if fs.fence_configured:
                present |= M.MAV_SYS_STATUS_GEOFENCE
            if fs.fence_enabled:
                enabled |= M.MAV_SYS_STATUS_GEOFENCE
            if not fs.fence_breached:
                healthy |= M.MAV_SYS_STATUS_GEOFENCE
            if fs.battery_level:
                healthy &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        if not c.armed:
            enabled &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if c.prearm_failure() is not None and not c.armed:
            healthy &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        drop_rate = errors = 0
        st = self.link_stats
        if st is not None:
            seen = st.accepted + st.filtered + st.routed + st.dropped
            drop_rate = min(10000, round(10000 * st.dropped / seen)) if seen else 0
            errors = min(65535, st.rejected)
        return self.mav.sys_status_encode(
            present, enabled, healthy, 0,
            int(b.voltage_v * 1000.0), int(b.current_a * 100.0), self.battery_pct(),
            drop_rate, errors, 0, 0, 0, 0,
        )  # fmt: skip

    def attitude(self, boot_ms: int) -> Message:
        """ATTITUDE: Euler angles of the FRD body in NED, FRD body rates."""
        s = self.vehicle.state
        roll, pitch, yaw = rot_enu_flu_to_euler_ned_frd(s.rot)
        p, q, r = flu_to_frd(s.p, s.q, s.r)
        return self.mav.attitude_encode(boot_ms, roll, pitch, yaw, p, q, r)

    def local_position_ned(self, boot_ms: int) -> Message:
        """LOCAL_POSITION_NED in the fleet's shared frame (origin: the fleet's home)."""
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
        rel = s.z - self.vehicle.copter.home_enu[2]
        return self.mav.global_position_int_encode(
            boot_ms, round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
            round(rel * 1000.0), _cm(vx), _cm(vy), _cm(vz), hdg,
        )  # fmt: skip

    def gps_raw_int(self, boot_ms: int) -> Message:
        """GPS_RAW_INT: a healthy 3D fix with ArduPilot SITL's accuracy figures."""
        s = self.vehicle.state
        lat, lon, alt = enu_to_geodetic(s.x, s.y, s.z, self.home)
        speed = math.hypot(s.vx, s.vy)
        cog = round(math.degrees(math.atan2(s.vx, s.vy)) * 100.0) % 36000 if speed > 0.2 else 0
        return self.mav.gps_raw_int_encode(
            boot_ms * 1000, M.GPS_FIX_TYPE_3D_FIX, round(lat * 1e7), round(lon * 1e7),
            round(alt * 1000.0), 121, 200, round(speed * 100.0), cog, 10,
            round(alt * 1000.0), 300, 500, 100, 0, 0,
        )  # fmt: skip

    def extended_sys_state(self, _boot_ms: int = 0) -> Message:
        """EXTENDED_SYS_STATE with the landed state."""
        landed = int(self.vehicle.copter.landed)
        return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, landed)

    def vfr_hud(self, _boot_ms: int = 0) -> Message:
        """VFR_HUD: speeds, heading, throttle and altitude."""
        s = self.vehicle.state
        speed = math.hypot(s.vx, s.vy)
        hdg = round(math.degrees(yaw_enu_to_ned(s.yaw))) % 360
        throttle = min(100, round(100.0 * self.vehicle.thrust_ratio / 2.0))
        return self.mav.vfr_hud_encode(speed, speed, hdg, throttle, self.home.alt_m + s.z, s.vz)

    def battery_pct(self) -> int:
        """Charge left [%], as the autopilot reckons it: used mAh against BATT_CAPACITY."""
        capacity = self.vehicle.params["BATT_CAPACITY"]
        if capacity <= 0:
            return -1
        used = self.vehicle.battery.consumed_mah
        return max(0, min(100, round(100.0 * (1.0 - used / capacity))))

    def battery_status(self, _boot_ms: int = 0) -> Message:
        """BATTERY_STATUS: per-cell voltages, current, charge used and left."""
        b = self.vehicle.battery
        cells = b.model.cells
        cell_mv = min(65534, round(b.voltage_v * 1000.0 / cells))
        volts = [cell_mv] * min(cells, 10) + [65535] * (10 - min(cells, 10))
        fs = self.vehicle.copter.failsafe
        level = 0 if fs is None else fs.battery_level
        charge = (
            M.MAV_BATTERY_CHARGE_STATE_OK, M.MAV_BATTERY_CHARGE_STATE_LOW,
            M.MAV_BATTERY_CHARGE_STATE_CRITICAL,
        )[level]  # fmt: skip
        return self.mav.battery_status_encode(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts,
            round(b.current_a * 100.0), round(b.consumed_mah), -1, self.battery_pct(),
            0, charge, [0, 0, 0, 0], 0, 0,
        )  # fmt: skip

    def home_position(self, _boot_ms: int = 0) -> Message:
        """HOME_POSITION: where RTL returns (set at arming and by DO_SET_HOME)."""
        x, y, z = self.vehicle.copter.home_enu
        lat, lon, alt = enu_to_geodetic(x, y, z, self.home)
        n, e, d = enu_to_ned(x, y, z)
        return self.mav.home_position_encode(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0), n, e, d,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0,
        )  # fmt: skip

    def system_time(self, boot_ms: int) -> Message:
        """SYSTEM_TIME: UNIX time that runs with sim time."""
        return self.mav.system_time_encode(round((self.epoch_s + boot_ms / 1000.0) * 1e6), boot_ms)

    def mission_current(self, _boot_ms: int = 0) -> Message:
        """MISSION_CURRENT: the AUTO mission's current item and state."""
        auto = self.vehicle.copter.auto
        if auto is None:
            return self.mav.mission_current_encode(0, 0, M.MISSION_STATE_NO_MISSION, 0)
        return self.mav.mission_current_encode(auto.current, auto.count, auto.state, 0)

    def position_target_local_ned(self, boot_ms: int) -> Message | None:
        """POSITION_TARGET_LOCAL_NED echoing the guided set-point, None without one."""
        t = self.vehicle.copter.guided_target
        if t is None:
            return None
        mask, pos, vel, yaw, rate = _target_fields(t)
        return self.mav.position_target_local_ned_encode(
            boot_ms, M.MAV_FRAME_LOCAL_NED, mask, *enu_to_ned(*pos), *enu_to_ned(*vel),
            0, 0, 0, yaw, rate,
        )  # fmt: skip

    def position_target_global_int(self, boot_ms: int) -> Message | None:
        """POSITION_TARGET_GLOBAL_INT echoing the guided set-point, None without one."""
        t = self.vehicle.copter.guided_target
        if t is None:
            return None
        mask, pos, vel, yaw, rate = _target_fields(t)
        lat, lon, _ = enu_to_geodetic(pos[0], pos[1], 0.0, self.home)
        rel = pos[2] - self.vehicle.copter.home_enu[2]
        return self.mav.position_target_global_int_encode(
            boot_ms, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, round(lat * 1e7),
            round(lon * 1e7), rel, *enu_to_ned(*vel), 0, 0, 0, yaw, rate,
        )  # fmt: skip

    def autopilot_version(self, _boot_ms: int = 0) -> Message:
        """AUTOPILOT_VERSION with the capabilities really implemented."""
        return self.mav.autopilot_version_encode(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.vehicle.sysid,
        )  # fmt: skip


def _target_fields(t: Target) -> tuple[int, Vec3, Vec3, float, float]:
    """type_mask, position and velocity [ENU], yaw and yaw rate [NED] of a guided target."""
    mask = (
        M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    )  # fmt: skip
    pos, vel = t.position, t.velocity
    if pos is None:
        mask |= _POS_IGNORE
        pos = (0.0, 0.0, 0.0)
    if vel is None:
        mask |= _VEL_IGNORE
        vel = (0.0, 0.0, 0.0)
    yaw, rate = t.yaw, t.yaw_rate
    if yaw is None:
        mask |= M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    if rate is None:
        mask |= M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    return (
        mask, pos, vel, 0.0 if yaw is None else yaw_enu_to_ned(yaw),
        0.0 if rate is None else yaw_rate_enu_to_ned(rate),
    )  # fmt: skip


_POS_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
)  # fmt: skip
_VEL_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)  # fmt: skip


def _cm(v: float) -> int:
    return max(-32768, min(32767, round(v * 100.0)))
