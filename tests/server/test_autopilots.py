"""The autopilot adapters: heartbeat decoding, mode commands, parameter encoding, failsafe."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.autopilots import adapter_for
from sitl.px4 import bytewise

M = mavlink2
MAV = M.MAVLink(None, 1, 1)


def _beat(autopilot: int, base: int, custom: int) -> M.MAVLink_message:
    return MAV.heartbeat_encode(M.MAV_TYPE_QUADROTOR, autopilot, base, custom, 0)


def test_the_adapter_follows_the_heartbeats_autopilot() -> None:
    assert adapter_for(M.MAV_AUTOPILOT_PX4).name == "px4"
    for other in (M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_AUTOPILOT_GENERIC, None):
        assert adapter_for(other).name == "ardupilot"


@pytest.mark.parametrize(
    ("native", "role"),
    [("OFFBOARD", "GUIDED"), ("LOITER", "LOITER"), ("LAND", "LAND"), ("RTL", "RTL"),
     ("MISSION", "AUTO"), ("TAKEOFF", "TAKEOFF"), ("POSCTL", "POSHOLD")],
)  # fmt: skip
def test_px4_modes_decode_to_the_servers_roles_and_back(native: str, role: str) -> None:
    px4 = adapter_for(M.MAV_AUTOPILOT_PX4)
    base, main, sub = mavutil.px4_map[native]
    assert px4.modes(_beat(M.MAV_AUTOPILOT_PX4, base, main << 16 | sub << 24)) == (role, native)
    if role != "TAKEOFF":
        assert px4.mode_params(role) == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


def test_ardupilot_modes_are_its_own() -> None:
    ap = adapter_for(M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    beat = _beat(M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, M.COPTER_MODE_GUIDED)
    assert ap.modes(beat) == ("GUIDED", "GUIDED")
    assert ap.mode_params("LOITER")[1] == M.COPTER_MODE_LOITER
    with pytest.raises(KeyError):
        adapter_for(M.MAV_AUTOPILOT_PX4).mode_params("SMART_RTL")  # PX4 has none


def test_parameters_and_take_off_as_each_autopilot_wants_them() -> None:
    px4, ap = adapter_for(M.MAV_AUTOPILOT_PX4), adapter_for(None)
    i32, f32 = M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_REAL32
    for value in (0, 2, 3, 300):
        wire = px4.encode(value, i32)
        assert wire == bytewise(value, i32) and px4.decode(wire, i32) == value  # as the SITL's
    assert px4.encode(2.5, f32) == 2.5 and ap.encode(3, i32) == 3.0
    assert px4.takeoff_param7(8.0, 488.0) == 496.0  # AMSL
    assert math.isnan(px4.takeoff_param7(8.0, None)) and ap.takeoff_param7(8.0, 488.0) == 8.0
    assert px4.failsafe.names == ("NAV_DLL_ACT", "COM_DL_LOSS_T")
    assert ap.failsafe.names == ("SYSID_MYGCS", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT")
    assert px4.failsafe.actions == {"rtl": 2, "land": 3}
