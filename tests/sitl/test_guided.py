"""Over UDP: guided set-points as ArduCopter reads them, and the GCS failsafe on real heartbeats."""

from __future__ import annotations

import math
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.setpoints import POS_IGNORE, VEL_IGNORE
from tests.sitl.conftest import RunningFleet
from tests.sitl.test_surface import airborne

M = mavlink2
ACC_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)  # fmt: skip
YAW_IGNORE = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
RATE_IGNORE = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def later(peer: object, seconds: float) -> object:
    """The LOCAL_POSITION_NED `seconds` of vehicle time after now."""
    peer.drain()  # type: ignore[attr-defined]
    first = peer.wait_for("LOCAL_POSITION_NED", 1)  # type: ignore[attr-defined]
    t = first.time_boot_ms + seconds * 1000.0
    return peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: m.time_boot_ms >= t,  # type: ignore[attr-defined]
                         timeout_s=30.0)  # fmt: skip


def test_global_position_velocity_and_body_frames(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    airborne(running, 1, 8.0)
    lat = round((47.397742 + 15.0 / 111194.9) * 1e7)
    mask = VEL_IGNORE | ACC_IGNORE | RATE_IGNORE
    sp = peer.mav.set_position_target_global_int_encode(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mask, lat, 85455940, 6.0, 0, 0, 0, 0, 0, 0,
        math.pi, 0,
    )  # fmt: skip
    peer.send(sp, addr)
    echo = peer.wait_for("POSITION_TARGET_GLOBAL_INT", 1, lambda m: m.lat_int == lat)
    assert echo.type_mask & VEL_IGNORE == VEL_IGNORE and abs(echo.alt - 6.0) < 0.01
    peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: math.dist((m.x, m.y, m.z), (15, 0, -6)) < 0.4,
                  timeout_s=20.0)  # fmt: skip
    peer.wait_for("ATTITUDE", 1, lambda m: abs(abs(m.yaw) - math.pi) < 0.1, timeout_s=10.0)
    # A position target does not time out: it is still held long after GUID_TIMEOUT.
    lp = later(peer, 2.0 * running.fleet.vehicles[0].params["GUID_TIMEOUT"])
    assert math.dist((lp.x, lp.y, lp.z), (15, 0, -6)) < 0.4

    # Body frame, heading south: 5 m "forward" is 5 m south of here.
    mask = VEL_IGNORE | ACC_IGNORE | YAW_IGNORE | RATE_IGNORE
    sp = peer.mav.set_position_target_local_ned_encode(
        0, 1, 1, M.MAV_FRAME_BODY_OFFSET_NED, mask, 5.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    peer.send(sp, addr)
    peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: math.dist((m.x, m.y, m.z), (10, 0, -6)) < 0.4,
                  timeout_s=20.0)  # fmt: skip

    # Velocity with a yaw rate: flies east while turning, then stops after GUID_TIMEOUT.
    mask = POS_IGNORE | ACC_IGNORE | YAW_IGNORE
    for _ in range(10):
        sp = peer.mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0.5
        )
        peer.send(sp, addr)
        time.sleep(0.05)
    peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: m.vy > 1.5, timeout_s=5.0)
    echo = peer.wait_for("POSITION_TARGET_LOCAL_NED", 1)
    assert echo.vy == 2.0 and echo.type_mask & POS_IGNORE == POS_IGNORE
    lp = later(peer, running.fleet.vehicles[0].params["GUID_TIMEOUT"] + 3.0)
    assert math.hypot(lp.vx, lp.vy) < 0.3  # stopped: the velocity target timed out


def test_gcs_heartbeats_lost_rtl_and_land(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(2)
    params = running.fleet.vehicles[1].params
    params.set("FS_GCS_ENABLE", 1)
    params.set("RTL_LOIT_TIME", 0)
    stop = threading.Event()

    def beat() -> None:
        hb = peer.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        while not stop.wait(0.05):  # 0.4 s of sim time at 8x: well inside FS_GCS_TIMEOUT
            peer.send(hb, addr)

    beater = threading.Thread(target=beat, daemon=True)
    beater.start()
    try:
        airborne(running, 2, 6.0)
        lat = round((47.397742 + 12.0 / 111194.9) * 1e7)
        item = peer.mav.mission_item_int_encode(2, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0, lat,
                                                85456602, 6.0)  # fmt: skip
        peer.send(item, addr)
        peer.wait_for("LOCAL_POSITION_NED", 2, lambda m: m.x > 11.5, timeout_s=15.0)
        hb = peer.wait_for("HEARTBEAT", 2)
        assert hb.custom_mode == M.COPTER_MODE_GUIDED and hb.system_status == M.MAV_STATE_ACTIVE
    finally:
        stop.set()
        beater.join()
    hb = peer.wait_for("HEARTBEAT", 2, lambda m: m.custom_mode == M.COPTER_MODE_RTL, timeout_s=5.0)
    assert hb.system_status == M.MAV_STATE_CRITICAL
    peer.wait_text(2, "GCS Failsafe")
    peer.wait_for("HEARTBEAT", 2, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                  timeout_s=20.0)  # fmt: skip
    lp = peer.wait_for("LOCAL_POSITION_NED", 2)
    assert math.dist((lp.x, lp.y, lp.z), (0.0, 5.0, 0.0)) < 0.5  # landed at home, by itself
