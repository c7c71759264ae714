"""The ArduCopter MAVLink surface over real UDP: modes, commands, acks, FTP, telemetry."""

from __future__ import annotations

import math
import struct

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.ftp import ERR_FILE_NOT_FOUND, OP_NAK, OP_OPEN_FILE_RO
from tests.sitl.conftest import RunningFleet
from tests.sitl.mavlink_peer import MavlinkPeer

M = mavlink2
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def booted(r: RunningFleet, sysid: int) -> None:
    r.peer.wait_for("HEARTBEAT", sysid, lambda m: m.system_status == M.MAV_STATE_STANDBY)


def airborne(r: RunningFleet, sysid: int, alt: float = 10.0) -> None:
    peer, addr = r.peer, r.addr(sysid)
    booted(r, sysid)
    assert peer.command(addr, sysid, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_GUIDED) == 0
    assert peer.command(addr, sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    assert peer.command(addr, sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt) == 0
    peer.wait_for("GLOBAL_POSITION_INT", sysid, lambda m: m.relative_alt > (alt - 0.3) * 1000,
                  timeout_s=15.0)  # fmt: skip


def test_every_command_is_answered_once_and_only_to_its_sender(running: RunningFleet) -> None:
    peer, other = running.peer, MavlinkPeer(sysid=254)
    try:
        addr = running.addr(1)
        other.send(other.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
                   addr)  # fmt: skip
        other.wait_for("HEARTBEAT", 1)  # learned: it gets telemetry now
        booted(running, 1)
        commands = [M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_DO_CHANGE_SPEED,
                    M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_FENCE_ENABLE,
                    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION,
                    M.MAV_CMD_NAV_LAND, M.MAV_CMD_PREFLIGHT_CALIBRATION, 31999]  # fmt: skip
        for command in commands:
            result = peer.command(addr, 1, command, 1.0, timeout_s=3.0)
            assert result in mavlink2.enums["MAV_RESULT"]
            result_int = peer.command_int(addr, 1, command, M.MAV_FRAME_GLOBAL_INT, (1.0,))
            assert result_int in (result, M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED,
                                  M.MAV_RESULT_FAILED)  # fmt: skip
        assert peer.command(addr, 1, 31999) == M.MAV_RESULT_UNSUPPORTED
        got = [m for _ in range(40) for m in other.recv_one()]
        assert any(m.get_type() == "HEARTBEAT" for m in got)
        assert not any(m.get_type() == "COMMAND_ACK" for m in got)
    finally:
        other.close()


def test_ftp_is_refused_at_once(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    name = b"@PARAM/param.pck"
    header = struct.pack("<HBBBBBBI", 7, 0, OP_OPEN_FILE_RO, len(name), 0, 0, 0, 0)
    payload = list((header + name).ljust(251, b"\0"))
    peer.drain()
    sent_at = peer.wait_for("ATTITUDE", 1).time_boot_ms
    peer.send(peer.mav.file_transfer_protocol_encode(0, 1, 1, payload), addr)
    reply = peer.wait_for("FILE_TRANSFER_PROTOCOL", 1, timeout_s=20.0)
    # "At once" on the vehicle's clock, so a busy machine cannot turn it into a verdict:
    # the NAK comes before the vehicle has flown another 0.5 s (MAVProxy waits 12 s).
    assert peer.wait_for("ATTITUDE", 1).time_boot_ms - sent_at < 500
    seq, _session, opcode, size, req, *_ = struct.unpack_from("<HBBBBBBI", bytes(reply.payload))
    assert (seq, opcode, size, req) == (8, OP_NAK, 1, OP_OPEN_FILE_RO)
    assert reply.payload[12] == ERR_FILE_NOT_FOUND
    assert reply.target_system == 255 and reply.target_component == 190


def test_modes_and_refusals(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(2)
    booted(running, 2)
    for mode in (M.COPTER_MODE_LOITER, M.COPTER_MODE_POSHOLD, M.COPTER_MODE_BRAKE,
                 M.COPTER_MODE_RTL, M.COPTER_MODE_LAND, M.COPTER_MODE_STABILIZE):  # fmt: skip
        peer.send(peer.mav.set_mode_encode(2, CUSTOM, mode), addr)
        ack = peer.wait_for("COMMAND_ACK", 2, lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        peer.wait_for("HEARTBEAT", 2, lambda m, mode=mode: m.custom_mode == mode)
    assert peer.command(addr, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_AUTO) == 4
    assert peer.command(addr, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_ACRO) == 4
    assert peer.command(addr, 2, M.MAV_CMD_DO_SET_MODE, 0, M.COPTER_MODE_GUIDED) == 2
    assert peer.command(addr, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_RTL) == 0
    assert peer.command(addr, 2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    peer.wait_text(2, "Mode change to AUTO failed: no mission")
    peer.wait_text(2, "Arm: Mode not armable")
    peer.wait_text(2, "no such mode")


def test_capabilities_and_telemetry(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    booted(running, 1)
    assert peer.command(addr, 1, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == 0
    av = peer.wait_for("AUTOPILOT_VERSION", 1)
    for bit in (
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
    ):
        assert av.capabilities & bit
    assert not av.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP
    ss = peer.wait_for("SYS_STATUS", 1)
    prearm = M.MAV_SYS_STATUS_PREARM_CHECK
    assert (
        ss.onboard_control_sensors_present & prearm and ss.onboard_control_sensors_health & prearm
    )
    gps = peer.wait_for("GPS_RAW_INT", 1)
    assert gps.fix_type == M.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible >= 6
    bat = peer.wait_for("BATTERY_STATUS", 1)
    assert bat.battery_remaining == 100 and 3000 < bat.voltages[0] < 4300
    st = peer.wait_for("SYSTEM_TIME", 1)
    assert st.time_unix_usec > 1.6e15
    home = peer.wait_for("HOME_POSITION", 1, timeout_s=5.0)
    assert (home.latitude, home.longitude) == pytest.approx((473977420, 85455940), abs=2)
    ext = peer.wait_for("EXTENDED_SYS_STATE", 1)
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    hz = 25
    peer.send(peer.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, hz, 1), addr)
    peer.drain()
    times = [peer.wait_for("ATTITUDE", 1).time_boot_ms for _ in range(6)]
    gaps = [b - a for a, b in zip(times[1:], times[2:], strict=False)]
    assert all(abs(g - 1000 / hz) <= 5 for g in gaps), gaps
    peer.send(peer.mav.request_data_stream_encode(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0), addr)
    peer.wait_for("SYSTEM_TIME", 1)
    peer.drain()
    peer.wait_for("SYSTEM_TIME", 1)
    with pytest.raises(TimeoutError):
        peer.wait_for("ATTITUDE", 1, timeout_s=0.5)  # the stream was stopped


def test_home_is_set_at_arming_and_by_command(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(2)
    booted(running, 2)
    # Home moved 0.001 deg north of the origin, then reset by arming on the spawn point.
    lat, lon = 47.398742, 8.545594
    assert peer.command(addr, 2, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, lat, lon, 488.0) == 0
    peer.send(peer.mav.command_long_encode(2, 1, M.MAV_CMD_GET_HOME_POSITION, 0, *[0] * 7), addr)
    # COMMAND_LONG carries degrees as float32: about 0.3 m of resolution here.
    home = peer.wait_for("HOME_POSITION", 2, lambda m: abs(m.latitude - lat * 1e7) < 50)
    assert home.x == pytest.approx(111.2, abs=0.5)  # north [m]
    assert peer.command(addr, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_GUIDED) == 0
    assert peer.command(addr, 2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    peer.wait_for(
        "HOME_POSITION", 2, lambda m: abs(m.x) < 0.1 and abs(m.y - 5.0) < 0.1, timeout_s=5.0
    )
    peer.wait_text(2, "Arming motors")


def test_guided_go_to_reposition_speed_and_yaw(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    airborne(running, 1, 10.0)
    peer.wait_text(1, "Took off")
    # MAVProxy's "guided": MISSION_ITEM_INT with current = 2, 20 m north.
    lat = round((47.397742 + 20.0 / 111194.9) * 1e7)
    item = peer.mav.mission_item_int_encode(1, 1, 0, REL, M.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0,
                                            lat, 85455940, 12.0)  # fmt: skip
    peer.send(item, addr)
    ack = peer.wait_for("MISSION_ACK", 1)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    tgt = peer.wait_for("POSITION_TARGET_GLOBAL_INT", 1)
    assert tgt.lat_int == pytest.approx(lat, abs=2) and tgt.alt == pytest.approx(12.0, abs=0.01)
    peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: math.dist((m.x, m.y, m.z), (20, 0, -12)) < 0.5,
                  timeout_s=20.0)  # fmt: skip
    # MAVSDK's goto_location: DO_REPOSITION as COMMAND_INT, absolute altitude, at 2 m/s.
    lat2 = round((47.397742 - 10.0 / 111194.9) * 1e7)
    flags = M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
    r = peer.command_int(addr, 1, M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT,
                         (2.0, flags, 0, 90.0), lat2, 85455940, 488.0 + 8.0)  # fmt: skip
    assert r == M.MAV_RESULT_ACCEPTED
    fastest = 0.0
    lp = None
    for _ in range(400):
        lp = peer.wait_for("LOCAL_POSITION_NED", 1, timeout_s=5.0)
        fastest = max(fastest, math.hypot(lp.vx, lp.vy))
        if math.dist((lp.x, lp.y, lp.z), (-10, 0, -8)) < 0.5:
            break
    assert lp is not None and math.dist((lp.x, lp.y, lp.z), (-10, 0, -8)) < 0.5
    assert 1.5 < fastest < 2.4  # DO_REPOSITION's ground speed, not WPNAV_SPEED
    att = peer.wait_for("ATTITUDE", 1, lambda m: abs(m.yaw - math.pi / 2) < 0.1, timeout_s=10.0)
    assert att is not None
    assert peer.command(addr, 1, M.MAV_CMD_CONDITION_YAW, 180.0, 30.0, 1, 0) == 0
    peer.wait_for("ATTITUDE", 1, lambda m: abs(abs(m.yaw) - math.pi) < 0.1, timeout_s=10.0)
    assert peer.command(addr, 1, M.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1) == 0
    assert running.fleet.vehicles[0].copter.wp_speed() == 3.0
