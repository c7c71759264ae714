"""Real ground-station clients against ``--autopilot px4``: MAVProxy shows PX4 modes, native
MAVSDK flies it (connect, telemetry, arm, take-off, goto, offboard velocity, mission upload
and start, RTL, land). Every step is checked on the vehicle's own telemetry too."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.bench import free_base_port
from sitl.px4 import PARAMS, PX4_MODES
from tests.sitl.mavlink_peer import MavlinkPeer
from tests.sitl.test_clients import MavProxy, east, latlon, north, until

pytestmark = pytest.mark.slow

M = mavlink2
SPEEDUP = 4.0
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def mode_of(m: M.MAVLink_message) -> str:
    return str(mavutil.interpret_px4_mode(m.base_mode, m.custom_mode))


@pytest.fixture
def px4_sitl() -> Iterator[tuple[int, MavlinkPeer]]:
    peer = MavlinkPeer(sysid=200)
    base = free_base_port(1)
    cmd = [sys.executable, "-m", "sitl", "-n", "1", "--autopilot", "px4", "--speedup",
           str(SPEEDUP), "--base-port", str(base), "--out", f"127.0.0.1:{peer.port}",
           "--data-dir", "", "--log-level", "WARNING"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        peer.wait_for("HEARTBEAT", 1, lambda m: m.system_status == M.MAV_STATE_STANDBY,
                      timeout_s=20.0)  # fmt: skip
        yield base + 1, peer
    finally:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        peer.close()


def test_mavproxy_shows_px4_modes(px4_sitl: tuple[int, MavlinkPeer], tmp_path: Path) -> None:
    """MAVProxy names PX4's modes (its prompt and "Mode X" lines) as the vehicle changes them.

    The modes are changed through pymavlink: MAVProxy 1.8's ``mode NAME`` hands pymavlink's
    PX4 mode tuple to COMMAND_LONG as one number and fails ("required argument is not a
    float"), a bug of that client, not of the vehicle.
    """
    port, peer = px4_sitl
    mp = MavProxy(port, tmp_path)
    addr = ("127.0.0.1", port)
    try:
        mp.wait_output(f"Received {len(PARAMS)} parameters", 30.0)
        mp.wait_output("Mode LOITER", 10.0)  # Hold, as PX4 names AUTO.LOITER
        for name in ("POSCTL", "ALTCTL", "MANUAL", "LOITER"):
            _base, main, sub = PX4_MODES[name]
            result = peer.command(addr, 1, M.MAV_CMD_DO_SET_MODE, CUSTOM, main, sub)
            assert result == M.MAV_RESULT_ACCEPTED
            peer.wait_for("HEARTBEAT", 1, lambda m, n=name: mode_of(m) == n, timeout_s=10.0)
            mp.wait_output(f"{name}>", 10.0)
        mp.send("param show MIS_TAKEOFF_ALT")
        mp.wait_output("MIS_TAKEOFF_ALT", 10.0)
        mp.send("arm throttle")
        peer.wait_for("HEARTBEAT", 1, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                      timeout_s=10.0)  # fmt: skip
    finally:
        mp.close()


def test_mavsdk_flies_px4(px4_sitl: tuple[int, MavlinkPeer]) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python is not installed")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    from mavsdk.plugins.offboard import Offboard, VelocityNedYaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    port, peer = px4_sitl
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)

    def wait(kind: str, cond: object, timeout_s: float) -> M.MAVLink_message:
        return peer.wait_for(kind, 1, cond, timeout_s=timeout_s)  # type: ignore[arg-type]

    try:
        assert int(sdk.add_any_connection(f"udpout://127.0.0.1:{port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == 1
        tel, act, par = Telemetry(system), Action(system), Param(system)
        raw, off = MissionRaw(system), Offboard(system)
        until(lambda: (h := tel.health()).is_armable and h.is_home_position_ok, 20.0, "armable")
        until(lambda: tel.flight_mode() == FlightMode.HOLD, 10.0, "MAVSDK sees Hold")
        assert par.get_param_float("MPC_XY_VEL_MAX") == 12.0
        assert par.get_param_int("NAV_DLL_ACT") == 0  # bytewise integers decode
        par.set_param_float("RTL_RETURN_ALT", 12.0)
        par.set_param_float("MPC_LAND_SPEED", 1.5)  # shorter landings keep the test quick

        act.set_takeoff_altitude(8.0)  # MIS_TAKEOFF_ALT on PX4
        act.arm()
        act.takeoff()
        until(lambda: tel.flight_mode() == FlightMode.TAKEOFF, 10.0, "AUTO.TAKEOFF")
        wait("GLOBAL_POSITION_INT", lambda m: m.relative_alt > 7600, 30.0)
        until(lambda: tel.flight_mode() == FlightMode.HOLD, 20.0, "Hold after take-off")

        home = tel.home()
        lat, lon = latlon(-12.0, 8.0)
        act.goto_location(lat, lon, home.absolute_altitude_m + 10.0, 90.0)
        wait("GLOBAL_POSITION_INT", lambda m: math.dist(
            (north(m.lat / 1e7), east(m.lon / 1e7), m.relative_alt / 1000), (-12, 8, 10)
        ) < 0.6, 40.0)  # fmt: skip
        assert tel.flight_mode() == FlightMode.HOLD

        off.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        time.sleep(0.3)  # the set-point stream PX4 wants before OFFBOARD
        off.start()
        until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 10.0, "OFFBOARD")
        off.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        wait("LOCAL_POSITION_NED", lambda m: m.vx > 1.5, 20.0)
        off.stop()  # MAVSDK switches to Hold

        lat0, lon0 = round(home.latitude_deg * 1e7), round(home.longitude_deg * 1e7)
        items = []
        for seq, (n, e) in enumerate(((10.0, 0.0), (10.0, 10.0), (0.0, 10.0))):
            la, lo = latlon(n, e)
            x, y = round(la * 1e7), round(lo * 1e7)
            items.append(MissionItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                     M.MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1, 0.0, 1.0, 0.0,
                                     math.nan, x, y, 10.0, 0))  # fmt: skip
        raw.upload_mission(items)
        back = raw.download_mission()
        assert [(b.seq, b.command, b.x, b.y, b.z) for b in back] == [
            (i.seq, i.command, i.x, i.y, i.z) for i in items
        ]  # PX4: no home item
        assert (lat0, lon0) != (back[0].x, back[0].y)
        raw.start_mission()
        until(lambda: tel.flight_mode() == FlightMode.MISSION, 10.0, "MISSION")
        for seq in range(3):
            wait("MISSION_ITEM_REACHED", lambda m, s=seq: m.seq == s, 60.0)
        until(lambda: tel.flight_mode() == FlightMode.HOLD, 10.0, "Hold after the mission")

        act.return_to_launch()
        until(lambda: tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 10.0, "RTL")
        near_home = lambda m: math.hypot(north(m.lat / 1e7), east(m.lon / 1e7)) < 1.0  # noqa: E731
        wait("GLOBAL_POSITION_INT", near_home, 60.0)
        act.land()
        until(lambda: tel.flight_mode() == FlightMode.LAND, 10.0, "LAND")
        until(lambda: not tel.armed(), 60.0, "MAVSDK sees the vehicle disarmed")
    finally:
        sdk.destroy()
