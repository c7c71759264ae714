"""PX4: OFFBOARD is the GUIDED role (set-points stream before the switch), take-off in
AUTO.TAKEOFF from Hold, NAV_DLL_ACT / COM_DL_LOSS_T failsafe, bytewise integer parameters."""

from __future__ import annotations

import math
import struct

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.autopilots import FailsafeParams, LimitParams

PX4_MODES: dict[str, tuple[int, int, int]] = dict(mavutil.px4_map)
"""PX4 mode name -> (base_mode, main mode, sub mode), pymavlink's table."""
ROLES = {
    "OFFBOARD": "GUIDED", "LOITER": "LOITER", "LAND": "LAND", "RTL": "RTL", "MISSION": "AUTO",
    "TAKEOFF": "TAKEOFF", "POSCTL": "POSHOLD", "ALTCTL": "ALT_HOLD", "MANUAL": "STABILIZE",
    "STABILIZED": "STABILIZE",
}  # fmt: skip
"""PX4 mode -> the role it plays in the server's (ArduPilot's) vocabulary."""
NATIVE = {role: name for name, role in ROLES.items() if name != "STABILIZED"}
INT_TYPES = frozenset({
    mavlink2.MAV_PARAM_TYPE_INT8, mavlink2.MAV_PARAM_TYPE_INT16, mavlink2.MAV_PARAM_TYPE_INT32,
    mavlink2.MAV_PARAM_TYPE_UINT8, mavlink2.MAV_PARAM_TYPE_UINT16, mavlink2.MAV_PARAM_TYPE_UINT32,
})  # fmt: skip


class Px4:
    """The PX4 adapter (see :class:`server.autopilots.Autopilot`)."""

    name = "px4"
    failsafe = FailsafeParams(
        watched=None, action="NAV_DLL_ACT", actions={"rtl": 2, "land": 3},
        timeout="COM_DL_LOSS_T", timeout_range_s=(5.0, 300.0),
    )  # fmt: skip
    limits = LimitParams(accel="MPC_ACC_HOR", speed="MPC_XY_VEL_MAX")
    setpoints_before_guided = True
    takeoff_role = "LOITER"

    def modes(self, msg: mavlink2.MAVLink_message) -> tuple[str, str]:
        native = str(mavutil.interpret_px4_mode(msg.base_mode, msg.custom_mode))
        return ROLES.get(native, native), native

    def mode_params(self, role: str) -> tuple[float, float, float]:
        _base, main, sub = PX4_MODES[NATIVE[role]]
        return (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def takeoff_param7(self, altitude_m: float, home_amsl_m: float | None) -> float:
        # PX4: AMSL; NaN takes MIS_TAKEOFF_ALT, which the server does not want
        return math.nan if home_amsl_m is None else home_amsl_m + altitude_m

    def encode(self, value: float, param_type: int) -> float:
        if param_type not in INT_TYPES:
            return value
        return float(struct.unpack("<f", struct.pack("<i", int(round(value))))[0])

    def decode(self, value: float, param_type: int) -> float:
        if param_type not in INT_TYPES:
            return value
        return float(struct.unpack("<i", struct.pack("<f", value))[0])


ADAPTER = Px4()
