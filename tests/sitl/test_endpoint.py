"""A fleet of two over real loopback UDP, driven by a pymavlink peer."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.sitl.conftest import RunningFleet

GUIDED, LAND = 4, 9
ACCEPTED, DENIED, UNSUPPORTED, FAILED = (
    mavlink2.MAV_RESULT_ACCEPTED, mavlink2.MAV_RESULT_DENIED, mavlink2.MAV_RESULT_UNSUPPORTED,
    mavlink2.MAV_RESULT_FAILED,
)  # fmt: skip
STANDBY = mavlink2.MAV_STATE_STANDBY


def booted(r: RunningFleet, sysid: int) -> None:
    """Wait until `sysid` has finished initialising (heartbeat STANDBY)."""
    r.peer.wait_for("HEARTBEAT", sysid, lambda m: m.system_status == STANDBY)


def set_guided(r: RunningFleet, sysid: int) -> int:
    return r.peer.command(
        r.addr(sysid), sysid, mavlink2.MAV_CMD_DO_SET_MODE,
        mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED,
    )  # fmt: skip


def test_heartbeats_from_both_vehicles(running: RunningFleet) -> None:
    peer = running.peer
    first = peer.wait_for("HEARTBEAT", 1)
    assert first.system_status == mavlink2.MAV_STATE_BOOT  # sent at sim time 0
    for sysid in (1, 2):
        hb = peer.wait_for("HEARTBEAT", sysid, lambda m: m.system_status != mavlink2.MAV_STATE_BOOT)
        assert hb.get_srcComponent() == 1
        assert hb.type == mavlink2.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mavlink2.MAV_STATE_STANDBY
    lp = peer.wait_for("LOCAL_POSITION_NED", 2)
    # Sysid 2 spawns 5 m east of home; every vehicle reports in the shared frame.
    assert (lp.x, lp.y, lp.z) == pytest.approx((0.0, 5.0, 0.0), abs=0.05)
    gp = peer.wait_for("GLOBAL_POSITION_INT", 1)
    assert (gp.lat, gp.lon) == pytest.approx((473977420, 85455940), abs=2)
    assert gp.alt == pytest.approx(488000, abs=50) and abs(gp.relative_alt) < 50


def test_guided_flight_over_udp(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    cmd = mavlink2
    booted(running, 1)
    assert peer.command(addr, 1, cmd.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == FAILED
    assert set_guided(running, 1) == ACCEPTED
    assert peer.command(addr, 1, cmd.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == FAILED
    assert peer.command(addr, 1, cmd.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    hb = peer.wait_for("HEARTBEAT", 1, lambda m: m.base_mode & cmd.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.custom_mode == GUIDED and hb.base_mode & cmd.MAV_MODE_FLAG_GUIDED_ENABLED
    assert hb.system_status == STANDBY  # ArduCopter: STANDBY until it leaves the ground
    assert peer.command(addr, 1, cmd.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == ACCEPTED
    peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: m.z < -4.7, timeout_s=10.0)
    hb = peer.wait_for("HEARTBEAT", 1)
    assert hb.system_status == cmd.MAV_STATE_ACTIVE

    mask = 0b0000_1101_1111_1000  # position only, yaw rate ignored
    goal = (8.0, -6.0, -7.0)
    sp = peer.mav.set_position_target_local_ned_encode(
        0, 1, 1, cmd.MAV_FRAME_LOCAL_NED, mask, *goal, 0, 0, 0, 0, 0, 0, math.pi / 2, 0
    )
    peer.send(sp, addr)
    lp = peer.wait_for(
        "LOCAL_POSITION_NED", 1, lambda m: math.dist((m.x, m.y, m.z), goal) < 0.3,
        timeout_s=15.0,
    )  # fmt: skip
    assert math.hypot(lp.vx, lp.vy) < 1.0
    att = peer.wait_for("ATTITUDE", 1, lambda m: abs(m.yaw - math.pi / 2) < 0.05, timeout_s=10.0)
    assert abs(att.roll) < 0.2 and abs(att.pitch) < 0.2
    # Sysid 2 never took off and is still on its spawn point.
    lp2 = peer.wait_for("LOCAL_POSITION_NED", 2)
    assert math.dist((lp2.x, lp2.y, lp2.z), (0.0, 5.0, 0.0)) < 0.05

    assert peer.command(addr, 1, cmd.MAV_CMD_NAV_LAND) == ACCEPTED
    peer.wait_for(
        "HEARTBEAT", 1,
        lambda m: not m.base_mode & cmd.MAV_MODE_FLAG_SAFETY_ARMED and m.custom_mode == LAND,
        timeout_s=30.0,
    )  # fmt: skip
    lp = peer.wait_for("LOCAL_POSITION_NED", 1)
    assert math.dist((lp.x, lp.y), goal[:2]) < 0.5 and abs(lp.z) < 0.1
    gp = peer.wait_for("GLOBAL_POSITION_INT", 1)
    assert abs(gp.relative_alt) < 100


def test_garbage_and_foreign_targets_are_ignored(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    peer.wait_for("HEARTBEAT", 1)
    peer.send_raw(b"\xfd\x09\x00\x00garbage" + bytes(range(256)), addr)
    peer.send_raw(b"", addr)
    # Arming aimed at system 7 must not arm system 1.
    peer.send(peer.mav.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), addr)
    peer.send_raw(b"\xfe\x01", addr)
    assert set_guided(running, 1) == ACCEPTED
    hb = peer.wait_for("HEARTBEAT", 1, lambda m: m.custom_mode == GUIDED)
    assert not hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    stats = running.fleet.links[0].endpoint.stats
    assert stats.rejected >= 1 and stats.filtered >= 1
    assert peer.command(addr, 1, 31999) == UNSUPPORTED


def test_stream_rates_and_requests(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(2)
    att_id = mavlink2.MAVLINK_MSG_ID_ATTITUDE
    r = peer.command(addr, 2, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, att_id, -1)
    assert r == ACCEPTED
    peer.wait_for("HEARTBEAT", 2)
    peer.latest.pop((2, "ATTITUDE"), None)
    peer.wait_for("HEARTBEAT", 2)
    peer.wait_for("HEARTBEAT", 2)
    assert (2, "ATTITUDE") not in peer.latest
    assert peer.command(addr, 2, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, att_id, 50_000) == ACCEPTED
    a = peer.wait_for("ATTITUDE", 2)
    b = peer.wait_for("ATTITUDE", 2)
    assert b.time_boot_ms - a.time_boot_ms == pytest.approx(50, abs=5)
    home_id = mavlink2.MAVLINK_MSG_ID_HOME_POSITION
    assert peer.command(addr, 2, mavlink2.MAV_CMD_REQUEST_MESSAGE, home_id) == ACCEPTED
    home = peer.wait_for("HOME_POSITION", 2)
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 5.0, 0.0))
    assert peer.command(addr, 2, mavlink2.MAV_CMD_REQUEST_MESSAGE, 9999) == DENIED


def test_parameter_protocol(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    peer.send(peer.mav.param_request_list_encode(1, 1), addr)
    first = peer.wait_for("PARAM_VALUE", 1)
    names = {first.param_id}
    for _ in range(first.param_count * 3):
        if len(names) == first.param_count:
            break
        names.add(peer.wait_for("PARAM_VALUE", 1).param_id)
    assert {"SYSID_THISMAV", "WPNAV_SPEED", "RTL_ALT", "LAND_SPEED"} <= names
    peer.send(peer.mav.param_set_encode(1, 1, b"RTL_ALT", 2500.0, 6), addr)
    pv = peer.wait_for("PARAM_VALUE", 1, lambda m: m.param_id == "RTL_ALT")
    assert pv.param_value == 2500.0
    peer.send(peer.mav.param_request_read_encode(1, 1, b"SYSID_THISMAV", -1), addr)
    pv = peer.wait_for("PARAM_VALUE", 1, lambda m: m.param_id == "SYSID_THISMAV")
    assert pv.param_value == 1.0
    assert running.fleet.vehicles[0].params["RTL_ALT"] == 2500.0
