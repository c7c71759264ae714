"""ArduCopter: roles are its own modes; GUIDED, arm, take-off; FS_GCS_* failsafe."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.autopilots import FailsafeParams, LimitParams

COPTER_MODES = {
    number: entry.name.removeprefix("COPTER_MODE_")
    for number, entry in mavlink2.enums["COPTER_MODE"].items()
    if not entry.name.endswith("ENUM_END")
}
MODE_NUMBERS = {name: number for number, name in COPTER_MODES.items()}


class ArduPilot:
    """The ArduCopter adapter (see :class:`server.autopilots.Autopilot`)."""

    name = "ardupilot"
    failsafe = FailsafeParams(
        watched="SYSID_MYGCS", action="FS_GCS_ENABLE", actions={"rtl": 1, "land": 5},
        timeout="FS_GCS_TIMEOUT", timeout_range_s=(2.0, 120.0),
    )  # fmt: skip
    limits = LimitParams(accel="WPNAV_ACCEL", speed="WPNAV_SPEED", scale=0.01)
    setpoints_before_guided = False
    takeoff_role = "GUIDED"

    def modes(self, msg: mavlink2.MAVLink_message) -> tuple[str, str]:
        name = COPTER_MODES.get(msg.custom_mode, f"MODE_{msg.custom_mode}")
        return name, name

    def mode_params(self, role: str) -> tuple[float, float, float]:
        return (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_NUMBERS[role], 0)

    def takeoff_param7(self, altitude_m: float, home_amsl_m: float | None) -> float:
        return altitude_m  # ArduCopter: above home

    def encode(self, value: float, param_type: int) -> float:
        return value  # ArduPilot casts

    def decode(self, value: float, param_type: int) -> float:
        return value


ADAPTER = ArduPilot()
