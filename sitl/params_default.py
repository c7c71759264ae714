"""ArduCopter's parameter set: real names, units and defaults, for ground-station setup pages.

Most of these are reported and stored only; the ones `Copter`, the failsafes
and the mission runner read are marked "used" in `USED`. Defaults are
ArduCopter 4.5's, except where the airframe decides (speeds, battery).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.vehicle_models import VehicleModel

I8 = mavlink2.MAV_PARAM_TYPE_INT8
I16 = mavlink2.MAV_PARAM_TYPE_INT16
I32 = mavlink2.MAV_PARAM_TYPE_INT32
F32 = mavlink2.MAV_PARAM_TYPE_REAL32

Spec = tuple[str, float, int, float, float]
"""name, default, MAV_PARAM_TYPE, low, high."""

USED = frozenset({
    "WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "WPNAV_ACCEL", "WPNAV_RADIUS",
    "PILOT_TKOFF_ALT", "GUID_TIMEOUT", "RTL_ALT", "RTL_LOIT_TIME", "LAND_SPEED", "LAND_ALT_LOW",
    "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "BATT_CAPACITY", "BATT_LOW_VOLT", "BATT_CRT_VOLT",
    "BATT_LOW_MAH", "BATT_CRT_MAH", "BATT_LOW_TIMER", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT",
    "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_RADIUS", "FENCE_ALT_MAX",
    "FENCE_MARGIN", "DISARM_DELAY", "SYSID_THISMAV", "SYSID_MYGCS", "ARMING_CHECK",
    "RALLY_LIMIT_KM", "RALLY_INCL_HOME", "SRTL_ACCURACY", "SRTL_POINTS", "FS_CRASH_CHECK",
})  # fmt: skip
"""Parameters that change the vehicle's behaviour."""

_INF = float("inf")


def _fixed(model: VehicleModel) -> list[Spec]:
    lim, bat = model.limits, model.battery
    speed = round(lim.max_speed_xy_mps * 100.0)
    cells = bat.cells
    return [
        ("WPNAV_SPEED", min(1000, speed), F32, 10, speed),
        ("WPNAV_SPEED_UP", round(lim.max_climb_mps * 100), F32, 10, 1000),
        ("WPNAV_SPEED_DN", round(lim.max_descent_mps * 100), F32, 10, 500),
        ("WPNAV_ACCEL", round(lim.decel_xy_mps2 * 100), F32, 50, 500),
        ("WPNAV_ACCEL_Z", 100, F32, 50, 500),
        ("WPNAV_RADIUS", 200, F32, 5, 1000),
        ("WPNAV_JERK", 1, F32, 1, 20),
        ("WPNAV_RFND_USE", 1, I8, 0, 1),
        ("LOIT_SPEED", min(1250, speed), F32, 20, 3500),
        ("LOIT_ACC_MAX", 500, F32, 100, 981),
        ("LOIT_BRK_ACCEL", 250, F32, 25, 250),
        ("LOIT_BRK_DELAY", 1, F32, 0, 2),
        ("LOIT_BRK_JERK", 500, F32, 500, 5000),
        ("LOIT_ANG_MAX", 0, F32, 0, 45),
        ("PILOT_TKOFF_ALT", 0, F32, 0, 1000),
        ("PILOT_SPEED_UP", 250, I16, 50, 500),
        ("PILOT_SPEED_DN", 0, I16, 0, 500),
        ("PILOT_ACCEL_Z", 250, I16, 50, 500),
        ("PILOT_THR_FILT", 0, F32, 0, 10),
        ("PILOT_THR_BHV", 0, I16, 0, 7),
        ("PILOT_Y_RATE", 202.5, F32, 1, 500),
        ("GUID_TIMEOUT", 3.0, F32, 0.1, 5),
        ("GUID_OPTIONS", 0, I32, 0, 255),
        ("RTL_ALT", 1500, I32, 30, 300000),
        ("RTL_ALT_FINAL", 0, I32, 0, 1000),
        ("RTL_ALT_TYPE", 0, I8, 0, 1),
        ("RTL_CLIMB_MIN", 0, I32, 0, 3000),
        ("RTL_CONE_SLOPE", 3, F32, 0.5, 10),
        ("RTL_LOIT_TIME", 5000, I32, 0, 60000),
        ("RTL_OPTIONS", 0, I32, 0, 4),
        ("RTL_SPEED", 0, I32, 0, 2000),
        ("LAND_SPEED", 50, I16, 30, 200),
        ("LAND_SPEED_HIGH", 0, I16, 0, 2500),
        ("LAND_ALT_LOW", 1000, I16, 100, 10000),
        ("LAND_REPOSITION", 1, I8, 0, 1),
        ("FS_GCS_ENABLE", 0, I8, 0, 7),
        ("FS_GCS_TIMEOUT", 5, F32, 2, 120),
        ("FS_THR_ENABLE", 0, I8, 0, 7),
        ("FS_THR_VALUE", 975, I16, 910, 1100),
        ("FS_OPTIONS", 0, I32, 0, 255),
        ("FS_EKF_ACTION", 1, I8, 1, 3),
        ("FS_EKF_THRESH", 0.8, F32, 0.6, 1),
        ("FS_CRASH_CHECK", 1, I8, 0, 1),
        ("FS_VIBE_ENABLE", 1, I8, 0, 1),
        ("FS_DR_ENABLE", 2, I8, 0, 6),
        ("FS_DR_TIMEOUT", 30, I16, 0, 120),
        ("BATT_MONITOR", 4, I8, 0, 30),
        ("BATT_CAPACITY", round(bat.capacity_mah), I32, 0, _INF),
        ("BATT_SERIAL_NUM", -1, I32, -1, _INF),
        ("BATT_LOW_VOLT", round(3.5 * cells, 2), F32, 0, 100),
        ("BATT_CRT_VOLT", 0, F32, 0, 100),
        ("BATT_LOW_MAH", 0, F32, 0, _INF),
        ("BATT_CRT_MAH", 0, F32, 0, _INF),
        ("BATT_LOW_TIMER", 10, I8, 0, 120),
        ("BATT_FS_LOW_ACT", 0, I8, 0, 7),
        ("BATT_FS_CRT_ACT", 0, I8, 0, 7),
        ("BATT_FS_VOLTSRC", 0, I8, 0, 1),
        ("BATT_ARM_VOLT", 0, F32, 0, 100),
        ("BATT_ARM_MAH", 0, I32, 0, _INF),
        ("BATT_VOLT_PIN", 13, I8, -1, 127),
        ("BATT_CURR_PIN", 12, I8, -1, 127),
        ("BATT_VOLT_MULT", 10.1, F32, 0, _INF),
        ("BATT_AMP_PERVLT", 17, F32, -_INF, _INF),
        ("BATT_AMP_OFFSET", 0, F32, -_INF, _INF),
        ("BATT_OPTIONS", 0, I32, 0, _INF),
        ("MOT_BAT_VOLT_MAX", 0, F32, 0, 100),
        ("MOT_BAT_VOLT_MIN", 0, F32, 0, 100),
        ("FENCE_ENABLE", 0, I8, 0, 1),
        ("FENCE_TYPE", 7, I8, 0, 15),
        ("FENCE_ACTION", 1, I8, 0, 7),
        ("FENCE_ALT_MAX", 100, F32, 10, 1000),
        ("FENCE_ALT_MIN", -10, F32, -100, 100),
        ("FENCE_RADIUS", 300, F32, 30, 10000),
        ("FENCE_MARGIN", 2, F32, 1, 10),
        ("FENCE_TOTAL", 0, I8, 0, 255),
        ("FENCE_RET_RALLY", 0, I8, 0, 1),
        ("FENCE_RET_ALT", 0, I16, 0, 32767),
        ("FENCE_AUTOENABLE", 0, I8, 0, 3),
        ("FENCE_OPTIONS", 0, I16, 0, 7),
        ("DISARM_DELAY", 10, I8, 0, 127),
        ("SYSID_MYGCS", 255, I16, 1, 255),
        ("SYSID_ENFORCE", 0, I8, 0, 1),
        ("ARMING_CHECK", 1, I32, 0, _INF),
        ("ARMING_REQUIRE", 1, I8, 0, 2),
        ("ARMING_ACCTHRESH", 0.75, F32, 0.25, 3),
        ("ARMING_RUDDER", 2, I8, 0, 2),
        ("ARMING_MIS_ITEMS", 0, I32, 0, _INF),
        ("ARMING_OPTIONS", 0, I32, 0, _INF),
        ("ANGLE_MAX", round(min(8000, 100 * 57.29578 * lim.max_tilt_rad)), I16, 1000, 8000),
        ("FRAME_CLASS", 1, I8, 0, 17),
        ("FRAME_TYPE", 1, I8, 0, 19),
        ("FLTMODE_CH", 5, I8, 0, 16),
        ("INITIAL_MODE", 0, I8, 0, 30),
        ("SIMPLE", 0, I8, 0, 63),
        ("SUPER_SIMPLE", 0, I8, 0, 63),
        ("LOG_BITMASK", 176126, I32, 0, _INF),
        ("LOG_BACKEND_TYPE", 1, I8, 0, 15),
        ("LOG_DISARMED", 0, I8, 0, 3),
        ("AHRS_EKF_TYPE", 3, I8, 0, 11),
        ("AHRS_ORIENTATION", 0, I8, 0, 101),
        ("AHRS_GPS_USE", 1, I8, 0, 2),
        ("AHRS_TRIM_X", 0, F32, -0.1745, 0.1745),
        ("AHRS_TRIM_Y", 0, F32, -0.1745, 0.1745),
        ("AHRS_TRIM_Z", 0, F32, -0.1745, 0.1745),
        ("EK3_ENABLE", 1, I8, 0, 1),
        ("EK3_SRC1_POSXY", 3, I8, 0, 6),
        ("EK3_SRC1_VELXY", 3, I8, 0, 6),
        ("EK3_SRC1_POSZ", 1, I8, 0, 4),
        ("EK3_SRC1_VELZ", 3, I8, 0, 6),
        ("EK3_SRC1_YAW", 1, I8, 0, 8),
        ("EK2_ENABLE", 0, I8, 0, 1),
        ("GPS_TYPE", 1, I8, 0, 30),
        ("GPS_TYPE2", 0, I8, 0, 30),
        ("GPS_AUTO_CONFIG", 1, I8, 0, 2),
        ("GPS_GNSS_MODE", 0, I8, 0, 255),
        ("GPS_HDOP_GOOD", 140, I16, 100, 900),
        ("GPS_MIN_ELEV", -100, I8, -100, 90),
        ("GPS_NAVFILTER", 8, I8, 0, 8),
        ("GPS_RATE_MS", 200, I16, 50, 200),
        ("COMPASS_ENABLE", 1, I8, 0, 1),
        ("COMPASS_USE", 1, I8, 0, 1),
        ("COMPASS_USE2", 1, I8, 0, 1),
        ("COMPASS_USE3", 1, I8, 0, 1),
        ("COMPASS_AUTODEC", 1, I8, 0, 1),
        ("COMPASS_DEC", 0, F32, -3.142, 3.142),
        ("COMPASS_LEARN", 0, I8, 0, 3),
        ("COMPASS_ORIENT", 0, I8, 0, 101),
        ("COMPASS_EXTERNAL", 1, I8, 0, 2),
        ("COMPASS_DEV_ID", 97539, I32, -_INF, _INF),
        ("COMPASS_DEV_ID2", 131874, I32, -_INF, _INF),
        ("COMPASS_DEV_ID3", 0, I32, -_INF, _INF),
        ("COMPASS_PRIO1_ID", 97539, I32, -_INF, _INF),
        ("COMPASS_PRIO2_ID", 131874, I32, -_INF, _INF),
        ("COMPASS_PRIO3_ID", 0, I32, -_INF, _INF),
        ("INS_GYRO_FILTER", 20, I16, 0, 256),
        ("INS_ACCEL_FILTER", 20, I16, 0, 256),
        ("INS_USE", 1, I8, 0, 1),
        ("INS_USE2", 1, I8, 0, 1),
        ("INS_USE3", 0, I8, 0, 1),
        ("INS_GYR_CAL", 1, I8, 0, 1),
        ("INS_TRIM_OPTION", 1, I8, 0, 2),
        ("INS_ACC_ID", 2753028, I32, -_INF, _INF),
        ("INS_ACC2_ID", 2753036, I32, -_INF, _INF),
        ("INS_GYR_ID", 2752772, I32, -_INF, _INF),
        ("INS_GYR2_ID", 2752780, I32, -_INF, _INF),
        ("BRD_SAFETYENABLE", 0, I8, 0, 1),
        ("BRD_SAFETY_DEFLT", 0, I8, 0, 1),
        ("BRD_TYPE", 0, I8, 0, 255),
        ("BRD_BOOT_DELAY", 0, I16, 0, 10000),
        ("MOT_PWM_TYPE", 0, I8, 0, 9),
        ("MOT_PWM_MIN", 1000, I16, 0, 2000),
        ("MOT_PWM_MAX", 2000, I16, 0, 2000),
        ("MOT_SPIN_ARM", 0.1, F32, 0, 0.2),
        ("MOT_SPIN_MIN", 0.15, F32, 0, 0.3),
        ("MOT_SPIN_MAX", 0.95, F32, 0.9, 1),
        ("MOT_THST_EXPO", 0.65, F32, -1, 1),
        ("MOT_THST_HOVER", round(1.0 / model.thrust_to_weight, 3), F32, 0.125, 0.6875),
        ("MOT_HOVER_LEARN", 2, I8, 0, 2),
        ("MOT_SAFE_DISARM", 0, I8, 0, 1),
        ("MOT_YAW_HEADROOM", 200, I16, 0, 500),
        ("ATC_ACCEL_P_MAX", 110000, F32, 0, 180000),
        ("ATC_ACCEL_R_MAX", 110000, F32, 0, 180000),
        ("ATC_ACCEL_Y_MAX", 27000, F32, 0, 72000),
        ("ATC_ANG_PIT_P", 4.5, F32, 3, 12),
        ("ATC_ANG_RLL_P", 4.5, F32, 3, 12),
        ("ATC_ANG_YAW_P", 4.5, F32, 3, 12),
        ("ATC_ANGLE_BOOST", 1, I8, 0, 1),
        ("ATC_RATE_FF_ENAB", 1, I8, 0, 1),
        ("ATC_SLEW_YAW", 6000, F32, 500, 18000),
        ("ATC_THR_MIX_MAN", 0.1, F32, 0.1, 0.9),
        ("ATC_THR_MIX_MAX", 0.5, F32, 0.5, 0.9),
        ("ATC_THR_MIX_MIN", 0.1, F32, 0.1, 0.25),
        ("PSC_ACCZ_P", 0.5, F32, 0.2, 1.5),
        ("PSC_ACCZ_I", 1.0, F32, 0, 3),
        ("PSC_ACCZ_D", 0, F32, 0, 0.4),
        ("PSC_ACCZ_IMAX", 800, F32, 0, 1000),
        ("PSC_POSXY_P", round(model.gains.pos_p_xy, 3), F32, 0.5, 2),
        ("PSC_POSZ_P", round(model.gains.pos_p_z, 3), F32, 1, 3),
        ("PSC_VELXY_P", round(model.gains.vel_p_xy, 3), F32, 0.1, 6),
        ("PSC_VELXY_I", round(model.gains.vel_i_xy, 3), F32, 0.02, 1),
        ("PSC_VELXY_D", 0.25, F32, 0, 1),
        ("PSC_VELXY_IMAX", 1000, F32, 0, 4500),
        ("PSC_VELZ_P", round(model.gains.vel_p_z, 3), F32, 1, 8),
        ("PSC_VELZ_I", round(model.gains.vel_i_z, 3), F32, 0.02, 1),
        ("PSC_ANGLE_MAX", 0, F32, 0, 45),
        ("PSC_JERK_XY", 5, F32, 1, 20),
        ("PSC_JERK_Z", 5, F32, 5, 50),
        ("CIRCLE_RADIUS", 1000, F32, 0, 200000),
        ("CIRCLE_RATE", 20, F32, -90, 90),
        ("CIRCLE_OPTIONS", 1, I16, 0, 7),
        ("AVOID_ENABLE", 3, I8, 0, 7),
        ("AVOID_MARGIN", 2, F32, 1, 10),
        ("AVOID_BEHAVE", 0, I8, 0, 1),
        ("PHLD_BRAKE_ANGLE", 3000, I16, 2000, 4500),
        ("PHLD_BRAKE_RATE", 8, I16, 4, 12),
        ("ACRO_RP_RATE", 360, F32, 1, 1080),
        ("ACRO_Y_RATE", 202.5, F32, 1, 360),
        ("ACRO_OPTIONS", 0, I8, 0, 3),
        ("THR_DZ", 100, I16, 0, 300),
        ("THROW_MOT_START", 0, I8, 0, 1),
        ("TERRAIN_ENABLE", 0, I8, 0, 1),
        ("TERRAIN_SPACING", 100, I16, 0, 500),
        ("MIS_TOTAL", 0, I16, 0, 32766),
        ("MIS_RESTART", 0, I8, 0, 1),
        ("MIS_OPTIONS", 0, I16, 0, 7),
        ("RALLY_TOTAL", 0, I8, 0, 255),
        ("RALLY_LIMIT_KM", 0.3, F32, 0, _INF),
        ("RALLY_INCL_HOME", 1, I8, 0, 1),
        ("SRTL_ACCURACY", 2, F32, 0, 10),
        ("SRTL_POINTS", 300, I16, 0, 500),
        ("SRTL_OPTIONS", 0, I32, 0, 4),
        ("AUTO_OPTIONS", 0, I32, 0, 255),
        ("RCMAP_ROLL", 1, I8, 1, 16),
        ("RCMAP_PITCH", 2, I8, 1, 16),
        ("RCMAP_THROTTLE", 3, I8, 1, 16),
        ("RCMAP_YAW", 4, I8, 1, 16),
        ("RC_OPTIONS", 32, I32, 0, _INF),
        ("RC_OVERRIDE_TIME", 3, F32, 0, 120),
        ("RC_PROTOCOLS", 1, I32, 0, _INF),
        ("RC_SPEED", 490, I16, 50, 490),
        ("RSSI_TYPE", 0, I8, 0, 5),
        ("SCHED_LOOP_RATE", 400, I16, 50, 400),
        ("SERVO_RATE", 50, I16, 25, 400),
        ("SIM_SPEEDUP", 1, F32, 0, _INF),
        ("STAT_RUNTIME", 0, I32, 0, _INF),
        ("STAT_FLTTIME", 0, I32, 0, _INF),
        ("STAT_BOOTCNT", 1, I16, 0, _INF),
        ("TELEM_DELAY", 0, I8, 0, 30),
        ("DEV_OPTIONS", 0, I32, 0, _INF),
        ("FORMAT_VERSION", 120, I16, 0, _INF),
    ]


_SERVO_FUNCTIONS = (33, 34, 35, 36)
"""Motor1..Motor4 on outputs 1..4 (SERVOn_FUNCTION)."""


def _families() -> list[Spec]:
    out: list[Spec] = []
    for mode_slot, mode in enumerate((0, 2, 5, 6, 9, 4), start=1):
        out.append((f"FLTMODE{mode_slot}", mode, I8, 0, 30))
    for ch in range(1, 17):
        out += [
            (f"RC{ch}_MIN", 1100, I16, 800, 2200), (f"RC{ch}_MAX", 1900, I16, 800, 2200),
            (f"RC{ch}_TRIM", 1500 if ch != 3 else 1100, I16, 800, 2200),
            (f"RC{ch}_DZ", 20 if ch != 3 else 30, I16, 0, 200),
            (f"RC{ch}_REVERSED", 0, I8, 0, 1), (f"RC{ch}_OPTION", 0, I16, 0, 500),
        ]  # fmt: skip
    for ch in range(1, 17):
        function = _SERVO_FUNCTIONS[ch - 1] if ch <= 4 else 0
        out += [
            (f"SERVO{ch}_MIN", 1100, I16, 800, 2200), (f"SERVO{ch}_MAX", 1900, I16, 800, 2200),
            (f"SERVO{ch}_TRIM", 1500, I16, 800, 2200), (f"SERVO{ch}_REVERSED", 0, I8, 0, 1),
            (f"SERVO{ch}_FUNCTION", function, I16, -1, 200),
        ]  # fmt: skip
    for port, (protocol, baud) in enumerate(((2, 115), (2, 57), (2, 57), (5, 38), (-1, 57))):
        out += [
            (f"SERIAL{port}_PROTOCOL", protocol, I8, -1, 50),
            (f"SERIAL{port}_BAUD", baud, I32, 1, 12500000),
        ]
    for link in range(4):
        for stream, rate in (("RAW_SENS", 0), ("EXT_STAT", 1), ("RC_CHAN", 0), ("RAW_CTRL", 0),
                             ("POSITION", 5), ("EXTRA1", 10), ("EXTRA2", 4), ("EXTRA3", 1),
                             ("PARAMS", 10), ("ADSB", 0)):  # fmt: skip
            out.append((f"SR{link}_{stream}", rate, I16, 0, 50))
    for axis in ("X", "Y", "Z"):
        out += [
            (f"INS_ACCOFFS_{axis}", 0.001, F32, -3.5, 3.5),
            (f"INS_ACCSCAL_{axis}", 1.001, F32, 0.8, 1.2),
            (f"INS_GYROFFS_{axis}", 0.0, F32, -_INF, _INF),
            (f"COMPASS_OFS_{axis}", 5.0, F32, -400, 400),
            (f"COMPASS_OFS2_{axis}", 5.0, F32, -400, 400),
        ]
    for axis in ("PIT", "RLL", "YAW"):
        yaw = axis == "YAW"
        p = 0.18 if yaw else 0.135
        out += [
            (f"ATC_RAT_{axis}_P", p, F32, 0.01, 2.5),
            (f"ATC_RAT_{axis}_I", 0.018 if yaw else p, F32, 0, 1),
            (f"ATC_RAT_{axis}_D", 0.0 if yaw else 0.0036, F32, 0, 0.05),
            (f"ATC_RAT_{axis}_IMAX", 0.5, F32, 0, 1),
            (f"ATC_RAT_{axis}_FF", 0.0, F32, 0, 0.5),
            (f"ATC_RAT_{axis}_FLTT", 20.0, F32, 0, 100),
            (f"ATC_RAT_{axis}_FLTD", 0.0 if yaw else 20.0, F32, 0, 100),
            (f"ATC_RAT_{axis}_FLTE", 2.5 if yaw else 0.0, F32, 0, 100),
        ]
    return out


def default_specs(sysid: int, model: VehicleModel) -> list[Spec]:
    """Every parameter of a fresh vehicle `sysid`, sorted by name (ArduPilot's listing order)."""
    specs = [("SYSID_THISMAV", float(sysid), I16, 1, 255), *_fixed(model), *_families()]
    return sorted(specs, key=lambda spec: spec[0])
