"""The PX4 flavour (--autopilot px4) over real UDP with pymavlink: modes, parameters, OFFBOARD,
take-off, the mission protocol without a home item, DO_REPOSITION, RTL and datalink loss."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.fleet import DEFAULT_HOME, Fleet
from sitl.frames import enu_to_geodetic
from sitl.mission import MissionItem
from sitl.px4 import PARAMS, PX4_MODES, bytewise, from_bytewise
from tests.sitl.conftest import start_fleet
from tests.sitl.mavlink_peer import MavlinkPeer
from tests.sitl.test_mission import download, upload

M = mavlink2
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@pytest.fixture
def px4() -> Iterator[tuple[Fleet, MavlinkPeer]]:
    peer = MavlinkPeer()
    fleet = start_fleet(peer, vehicles=1, autopilot="px4")
    thread = threading.Thread(target=fleet.run, daemon=True)
    thread.start()
    try:
        peer.wait_for("HEARTBEAT", 1, timeout_s=10.0)
        yield fleet, peer
    finally:
        fleet.stop()
        thread.join(10.0)
        fleet.close()
        peer.close()


def addr(fleet: Fleet) -> tuple[str, int]:
    return ("127.0.0.1", fleet.config.base_port + 1)


def mode_of(hb: M.MAVLink_message) -> str:
    return str(mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode))


def wait_mode(peer: MavlinkPeer, name: str, timeout_s: float = 10.0) -> M.MAVLink_message:
    return peer.wait_for("HEARTBEAT", 1, lambda m: mode_of(m) == name, timeout_s=timeout_s)


def set_mode(peer: MavlinkPeer, fleet: Fleet, name: str) -> int:
    _base, main, sub = PX4_MODES[name]
    return peer.command(addr(fleet), 1, M.MAV_CMD_DO_SET_MODE, CUSTOM, main, sub)


def param(peer: MavlinkPeer, fleet: Fleet, name: str) -> float:
    peer.send(peer.mav.param_request_read_encode(1, 1, name.encode(), -1), addr(fleet))
    pv = peer.wait_for("PARAM_VALUE", 1, lambda m: m.param_id == name)
    return from_bytewise(pv.param_value, pv.param_type)


def set_param(peer: MavlinkPeer, fleet: Fleet, name: str, value: float, ptype: int) -> float:
    peer.send(peer.mav.param_set_encode(1, 1, name.encode(), bytewise(value, ptype), ptype),
              addr(fleet))  # fmt: skip
    pv = peer.wait_for("PARAM_VALUE", 1, lambda m: m.param_id == name)
    return from_bytewise(pv.param_value, pv.param_type)


def arm(peer: MavlinkPeer, fleet: Fleet) -> None:
    """Arm, asking again while the vehicle is still booting (TEMPORARILY_REJECTED)."""
    deadline = time.monotonic() + 10.0
    while True:
        result = peer.command(addr(fleet), 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result == M.MAV_RESULT_ACCEPTED:
            return
        assert result == M.MAV_RESULT_TEMPORARILY_REJECTED and time.monotonic() < deadline
        time.sleep(0.1)


def beat(peer: MavlinkPeer, fleet: Fleet) -> None:
    peer.send(peer.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0),
              addr(fleet))  # fmt: skip


def test_heartbeat_modes_and_parameters_are_px4s(px4: tuple[Fleet, MavlinkPeer]) -> None:
    fleet, peer = px4
    hb = wait_mode(peer, "LOITER")  # PX4 boots in Hold
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & CUSTOM
    assert hb.custom_mode == (mavutil.PX4_CUSTOM_MAIN_MODE_AUTO << 16
                              | mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER << 24)  # fmt: skip
    for name in ("ALTCTL", "POSCTL", "MANUAL", "LOITER"):
        assert set_mode(peer, fleet, name) == M.MAV_RESULT_ACCEPTED
        wait_mode(peer, name)
    _b, main, sub = PX4_MODES["POSCTL"]
    peer.send(peer.mav.set_mode_encode(1, CUSTOM, main << 16 | sub << 24), addr(fleet))
    wait_mode(peer, "POSCTL")
    # OFFBOARD without set-points is refused, as PX4 refuses it
    assert set_mode(peer, fleet, "OFFBOARD") == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Offboard is currently not available" in peer.wait_text(1, "Offboard")

    peer.send(peer.mav.param_request_list_encode(1, 1), addr(fleet))
    values: dict[str, float] = {}
    deadline = time.monotonic() + 10.0
    while len(values) < len(PARAMS) and time.monotonic() < deadline:
        for m in peer.recv_one():
            if m.get_type() == "PARAM_VALUE":
                assert m.param_count == len(PARAMS)
                values[m.param_id] = from_bytewise(m.param_value, m.param_type)
    assert values["MPC_XY_VEL_MAX"] == 12.0 and values["MPC_ACC_HOR"] == 3.0
    assert values["MIS_TAKEOFF_ALT"] == 2.5 and values["NAV_DLL_ACT"] == 0
    assert values["COM_DL_LOSS_T"] == 10 and values["RTL_RETURN_ALT"] == 60.0
    assert values["MAV_SYS_ID"] == 1 and values["COM_OF_LOSS_T"] == 1.0
    assert set_param(peer, fleet, "MPC_XY_CRUISE", 3.0, M.MAV_PARAM_TYPE_REAL32) == 3.0
    assert fleet.vehicles[0].params["WPNAV_SPEED"] == 300.0  # it drives the waypoint speed
    assert set_param(peer, fleet, "NAV_DLL_ACT", 2, M.MAV_PARAM_TYPE_INT32) == 2
    assert fleet.vehicles[0].params["FS_GCS_ENABLE"] == 1  # RTL
    assert set_param(peer, fleet, "MAV_SYS_ID", 7, M.MAV_PARAM_TYPE_INT32) == 1  # read-only
    ver = fleet.links[0].telemetry.build(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0)
    assert ver is not None and ver.flight_sw_version >> 16 == (1 << 8) | 15
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def _stream(peer: MavlinkPeer, fleet: Fleet, stop: threading.Event, up_mps: float) -> None:
    """Velocity set-points every 20 ms of wall time (at 8x, 6 Hz of vehicle time)."""
    mask = (
        M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
        | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    )  # fmt: skip
    while not stop.is_set():
        peer.send(peer.mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 1.0, 0.5, -up_mps, 0, 0, 0, 0, 0,
        ), addr(fleet))  # fmt: skip
        time.sleep(0.02)


def test_offboard_takeoff_and_leaving_it_on_set_point_loss(px4: tuple[Fleet, MavlinkPeer]) -> None:
    fleet, peer = px4
    a = addr(fleet)
    assert set_param(peer, fleet, "MIS_TAKEOFF_ALT", 4.0, M.MAV_PARAM_TYPE_REAL32) == 4.0
    arm(peer, fleet)
    peer.send(peer.mav.command_long_encode(1, 1, M.MAV_CMD_NAV_TAKEOFF, 0, *([math.nan] * 7)), a)
    wait_mode(peer, "TAKEOFF")
    wait_mode(peer, "LOITER", 20.0)  # then Hold, at MIS_TAKEOFF_ALT
    gp = peer.wait_for("GLOBAL_POSITION_INT", 1)
    assert gp.relative_alt == pytest.approx(4000, abs=300)

    stop = threading.Event()
    sender = threading.Thread(target=_stream, args=(peer, fleet, stop, 0.0), daemon=True)
    sender.start()
    try:
        time.sleep(0.3)  # 2.4 s of vehicle time: a stream PX4 accepts
        assert set_mode(peer, fleet, "OFFBOARD") == M.MAV_RESULT_ACCEPTED
        wait_mode(peer, "OFFBOARD")
        start = peer.wait_for("LOCAL_POSITION_NED", 1)
        moved = peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: m.x - start.x > 3.0, 10.0)
        assert moved.vx > 0.5  # flying the velocity set-point (north 1 m/s)
    finally:
        stop.set()
        sender.join(2.0)
    wait_mode(peer, "POSCTL", 5.0)  # COM_OBL_RC_ACT 0: position mode
    assert peer.wait_text(1, "offboard signal lost")


def test_px4_mission_reposition_rtl_and_datalink_loss(px4: tuple[Fleet, MavlinkPeer]) -> None:
    fleet, peer = px4
    a = addr(fleet)
    items = []
    for seq, (e, n) in enumerate(((0.0, 12.0), (10.0, 12.0), (10.0, 0.0))):
        lat, lon, _ = enu_to_geodetic(e, n, 0.0, DEFAULT_HOME)
        items.append(MissionItem(seq, REL, M.MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1, 0, 1.0, 0,
                                 math.nan, round(lat * 1e7), round(lon * 1e7), 6.0))  # fmt: skip
    assert upload(peer, a, 1, items) == M.MAV_MISSION_ACCEPTED
    back = download(peer, a, 1)
    assert len(back) == 3  # no home item at sequence 0
    assert [(i.x, i.y, i.z) for i in back] == [(i.x, i.y, i.z) for i in items]
    assert set_param(peer, fleet, "RTL_RETURN_ALT", 8.0, M.MAV_PARAM_TYPE_REAL32) == 8.0
    assert set_param(peer, fleet, "MIS_TAKEOFF_ALT", 6.0, M.MAV_PARAM_TYPE_REAL32) == 6.0
    arm(peer, fleet)
    assert peer.command(a, 1, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == M.MAV_RESULT_ACCEPTED
    wait_mode(peer, "LOITER", 20.0)
    assert peer.command(a, 1, M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED
    wait_mode(peer, "MISSION")
    for seq in range(3):
        peer.wait_for("MISSION_ITEM_REACHED", 1, lambda m, s=seq: m.seq == s, timeout_s=30.0)
    wait_mode(peer, "LOITER", 10.0)  # a finished mission holds
    cur = peer.wait_for("MISSION_CURRENT", 1)
    assert cur.seq == 2 and cur.total == 3
    assert not [t for _s, t in peer.statustexts if t.startswith("Reached command")]

    lat, lon, _ = enu_to_geodetic(-8.0, 5.0, 0.0, DEFAULT_HOME)
    amsl = DEFAULT_HOME.alt_m + 9.0
    x, y = round(lat * 1e7), round(lon * 1e7)
    result = peer.command_int(a, 1, M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT,
                              (-1, 1, 0, math.nan), x, y, amsl)  # fmt: skip
    assert result == M.MAV_RESULT_ACCEPTED
    lp = peer.wait_for("LOCAL_POSITION_NED", 1, lambda m: math.dist((m.y, m.x, -m.z),
                       (-8.0, 5.0, 9.0)) < 0.7, timeout_s=30.0)  # fmt: skip
    assert mode_of(peer.wait_for("HEARTBEAT", 1)) == "LOITER"  # a reposition holds there
    assert lp is not None

    # datalink loss: NAV_DLL_ACT 3 (land) after COM_DL_LOSS_T without a ground station
    assert set_param(peer, fleet, "NAV_DLL_ACT", 3, M.MAV_PARAM_TYPE_INT32) == 3
    assert set_param(peer, fleet, "COM_DL_LOSS_T", 5, M.MAV_PARAM_TYPE_INT32) == 5
    beat(peer, fleet)
    wait_mode(peer, "LAND", 10.0)  # 5 s of vehicle time later
    assert peer.command(a, 1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    wait_mode(peer, "RTL")
    peer.wait_for("HEARTBEAT", 1, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                  timeout_s=60.0)  # fmt: skip
    gp = peer.wait_for("GLOBAL_POSITION_INT", 1)
    assert abs(gp.relative_alt) < 200
