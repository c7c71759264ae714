"""Real ground-station clients fly a SITL process: MAVProxy (over its stdin) and native MAVSDK.

Each connects and downloads every parameter, arms and takes off to 10 m, flies a
guided point, uploads a 4-item mission and downloads it back unchanged, flies it
in AUTO, then RTLs, lands and disarms. Every step is checked against the
vehicle's own telemetry, received by an independent pymavlink peer.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.params import ParamTable
from sitl.vehicle_models import QUAD_1500
from tests.sitl.mavlink_peer import MavlinkPeer
from tests.sitl.test_cli import free_base_port

pytestmark = pytest.mark.slow

M = mavlink2
SPEEDUP = 8.0
LAT0, LON0 = 47.397742, 8.545594
M_PER_DEG_LAT = 111194.9
PARAM_COUNT = len(ParamTable(1, QUAD_1500))


@dataclass
class Sitl:
    proc: subprocess.Popen[bytes]
    peer: MavlinkPeer
    base_port: int

    def port(self, sysid: int) -> int:
        return self.base_port + sysid


@pytest.fixture
def sitl(request: pytest.FixtureRequest) -> Iterator[Sitl]:
    param = getattr(request, "param", 1)
    vehicles, extra = param if isinstance(param, tuple) else (param, [])
    peer = MavlinkPeer(sysid=200)
    base = free_base_port(vehicles)
    cmd = [sys.executable, "-m", "sitl", "-n", str(vehicles), "--speedup", str(SPEEDUP),
           "--base-port", str(base), "--out", f"127.0.0.1:{peer.port}", "--data-dir", "",
           "--log-level", "WARNING", *extra]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        for sysid in range(1, vehicles + 1):
            peer.wait_for("HEARTBEAT", sysid, lambda m: m.system_status == M.MAV_STATE_STANDBY,
                          timeout_s=20.0)  # fmt: skip
        yield Sitl(proc, peer, base)
    finally:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        peer.close()


def north(lat_deg: float) -> float:
    """Metres north of the fleet's origin."""
    return (lat_deg - LAT0) * M_PER_DEG_LAT


def east(lon_deg: float) -> float:
    """Metres east of the fleet's origin."""
    return (lon_deg - LON0) * M_PER_DEG_LAT * math.cos(math.radians(LAT0))


def latlon(n: float, e: float) -> tuple[float, float]:
    return LAT0 + n / M_PER_DEG_LAT, LON0 + e / (M_PER_DEG_LAT * math.cos(math.radians(LAT0)))


def square(side: float) -> list[tuple[float, float]]:
    """The mission's four corners [m north, m east], the last one over home."""
    return [(side, 0.0), (side, side), (0.0, side), (0.0, 0.0)]


def wait(peer: MavlinkPeer, kind: str, cond: Callable[[M.MAVLink_message], bool],
         timeout_s: float, sysid: int = 1) -> M.MAVLink_message:  # fmt: skip
    return peer.wait_for(kind, sysid, cond, timeout_s=timeout_s)


def check_mission_flown(peer: MavlinkPeer, side: float, last_seq: int, sysid: int = 1) -> None:
    """Every item reached in order, at the corners the telemetry shows."""
    for seq, (n, e) in enumerate(square(side), start=1):
        wait(peer, "MISSION_ITEM_REACHED", lambda m, s=seq: m.seq == s, 60.0, sysid)
        peer.wait_text(sysid, f"Reached command #{seq}", 2.0)  # ArduCopter's STATUSTEXT
        lp = wait(peer, "LOCAL_POSITION_NED", lambda _m: True, 2.0, sysid)
        assert math.dist((lp.x, lp.y), (n, e)) < 2.5, (seq, lp)
    assert seq == last_seq


def check_rtl_landed(peer: MavlinkPeer, sysid: int = 1) -> None:
    wait(peer, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_RTL, 10.0, sysid)
    wait(peer, "HEARTBEAT", lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 120.0, sysid)
    ext = wait(peer, "EXTENDED_SYS_STATE", lambda _m: True, 5.0, sysid)
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    gp = wait(peer, "GLOBAL_POSITION_INT", lambda _m: True, 5.0, sysid)
    assert math.dist((north(gp.lat / 1e7), east(gp.lon / 1e7)), (0.0, 0.0)) < 1.0
    assert abs(gp.relative_alt) < 150


# --- MAVProxy ------------------------------------------------------------------------


class MavProxy:
    """mavproxy.py driven through its stdin, its output collected in a file."""

    def __init__(self, port: int, workdir: Path, target: int = 1, master: str = "udpout") -> None:
        exe = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
        if exe is None:
            pytest.skip("mavproxy.py is not installed (pip install MAVProxy)")
        self.out_path = workdir / "mavproxy.out"
        self.out = self.out_path.open("wb")
        modules = "mode,arm,param,wp,cmdlong,misc,ftp,fence,rally"
        cmd = [sys.executable, exe, f"--master={master}:127.0.0.1:{port}", "--source-system=255",
               f"--target-system={target}", f"--default-modules={modules}", "--nowait"]  # fmt: skip
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=self.out,
                                     stderr=subprocess.STDOUT, cwd=workdir, env=env)  # fmt: skip

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((line + "\n").encode())
        self.proc.stdin.flush()

    def output(self) -> str:
        return self.out_path.read_text(errors="replace")

    def wait_output(self, text: str, timeout_s: float, times: int = 1) -> str:
        """The output once `text` has appeared in it `times` times."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            out = self.output()
            if out.count(text) >= times:
                return out
            if self.proc.poll() is not None:
                pytest.fail(f"mavproxy exited ({self.proc.returncode}):\n{out[-2000:]}")
            time.sleep(0.05)
        raise TimeoutError(f"{text!r} not in mavproxy's output:\n{self.output()[-2000:]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.out.close()


def write_wpl(path: Path, side: float) -> list[tuple[int, float, float, float]]:
    """A QGC WPL 110 file: home, then the square at 10 m; returns (command, lat, lon, alt)."""
    rows = [(M.MAV_CMD_NAV_WAYPOINT, LAT0, LON0, 488.0)]
    for n, e in square(side):
        lat, lon = latlon(n, e)
        rows.append((M.MAV_CMD_NAV_WAYPOINT, round(lat, 7), round(lon, 7), 10.0))
    lines = ["QGC WPL 110"]
    for seq, (command, lat, lon, alt) in enumerate(rows):
        frame = M.MAV_FRAME_GLOBAL if seq == 0 else M.MAV_FRAME_GLOBAL_RELATIVE_ALT
        lines.append(f"{seq}\t{int(seq == 0)}\t{frame}\t{command}\t0\t1\t0\t0\t"
                     f"{lat:.7f}\t{lon:.7f}\t{alt:.6f}\t1")  # fmt: skip
    path.write_text("\n".join(lines) + "\n")
    return rows


def read_wpl(path: Path) -> list[tuple[int, float, float, float]]:
    rows = []
    for line in path.read_text().splitlines()[1:]:
        f = line.split("\t")
        rows.append((int(f[3]), float(f[8]), float(f[9]), float(f[10])))
    return rows


def test_mavproxy_flies_it(sitl: Sitl, tmp_path: Path) -> None:
    peer = sitl.peer
    mp = MavProxy(sitl.port(1), tmp_path)
    try:
        t0 = time.monotonic()
        out = mp.wait_output(f"Received {PARAM_COUNT} parameters", 30.0)
        assert time.monotonic() - t0 < 15.0  # FTP refused at once: no 12 s FTP wait first
        assert "(ftp)" not in out
        # The peer read nothing during the download: a full socket would drop the echoes.
        peer.drain()
        mp.send("param set LAND_SPEED 150")
        mp.send("param set RTL_LOIT_TIME 1000")
        for name, value in (("LAND_SPEED", 150.0), ("RTL_LOIT_TIME", 1000.0)):
            pv = wait(peer, "PARAM_VALUE", lambda m, n=name: m.param_id == n, 10.0)
            assert pv.param_value == value
        mp.send("mode guided")
        wait(peer, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_GUIDED, 10.0)
        mp.send("arm throttle")
        wait(peer, "HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 10.0)
        mp.send("takeoff 10")
        wait(peer, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9700, 30.0)
        lat, lon = latlon(15.0, -10.0)
        mp.send(f"guided {lat:.7f} {lon:.7f} 12")
        gp = wait(peer, "GLOBAL_POSITION_INT", lambda m: math.dist(
            (north(m.lat / 1e7), east(m.lon / 1e7), m.relative_alt / 1000), (15, -10, 12)
        ) < 0.5, 30.0)  # fmt: skip
        assert gp.hdg != 65535

        rows = write_wpl(tmp_path / "square.txt", 20.0)
        mp.send(f"wp load {tmp_path / 'square.txt'}")
        mp.wait_output("Sent all 5 waypoints", 20.0)
        (tmp_path / "way.txt").unlink(missing_ok=True)
        mp.send("wp list")
        mp.wait_output("Saved 5 waypoints to way.txt", 20.0)
        back = read_wpl(tmp_path / "way.txt")
        assert len(back) == len(rows)
        # MAVProxy keeps loaded waypoints as float32 degrees (about 1e-6 deg here), so the
        # file and the round trip agree to that; the vehicle's own copy is exact (test_mission).
        for (c1, la1, lo1, al1), (c2, la2, lo2, al2) in zip(rows[1:], back[1:], strict=True):
            assert c1 == c2 and al1 == pytest.approx(al2, abs=1e-4)
            assert (la1, lo1) == pytest.approx((la2, lo2), abs=1e-6)
        assert back[0][1:3] == pytest.approx((LAT0, LON0), abs=1e-6)  # item 0: home
        (tmp_path / "way.txt").rename(tmp_path / "first.txt")
        mp.send("wp list")
        mp.wait_output("Saved 5 waypoints to way.txt", 20.0, times=2)
        assert (tmp_path / "way.txt").read_text() == (tmp_path / "first.txt").read_text()

        mp.send("mode auto")
        wait(peer, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_AUTO, 10.0)
        check_mission_flown(peer, 20.0, 4)
        mp.wait_output("Reached command #4", 5.0)  # MAVProxy's console shows the STATUSTEXT
        mp.send("mode rtl")
        check_rtl_landed(peer)
        assert "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in mp.output()
    finally:
        mp.close()


@pytest.mark.parametrize("sitl", [(3, ["--relay-fleet"])], indirect=True)
def test_mavproxy_picks_one_vehicle_of_three_on_a_shared_port(sitl: Sitl, tmp_path: Path) -> None:
    """With --relay-fleet vehicles 1..3 all answer on vehicle 1's port; MAVProxy targets
    system 2 there."""
    peer = sitl.peer
    mp = MavProxy(sitl.port(1), tmp_path, target=2)
    try:
        mp.wait_output(f"Received {PARAM_COUNT} parameters", 30.0)
        mp.send("mode guided")
        wait(peer, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_GUIDED, 10.0, sysid=2)
        mp.send("arm throttle")
        mp.send("takeoff 5")
        wait(peer, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 4700, 30.0, sysid=2)
        for other in (1, 3):
            hb = wait(peer, "HEARTBEAT", lambda _m: True, 5.0, sysid=other)
            assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.custom_mode == M.COPTER_MODE_STABILIZE
        mp.send("param show SYSID_THISMAV")
        mp.wait_output("SYSID_THISMAV    2", 10.0)
    finally:
        mp.close()


# --- MAVSDK (native binding) --------------------------------------------------------------


def until(cond: Callable[[], object], timeout_s: float, what: str) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.02)
    raise TimeoutError(what)


def test_mavsdk_flies_it(sitl: Sitl) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python is not installed")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    peer = sitl.peer
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    try:
        assert int(sdk.add_any_connection(f"udpout://127.0.0.1:{sitl.port(1)}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == 1
        tel, act, par, raw = Telemetry(system), Action(system), Param(system), MissionRaw(system)
        health = until(lambda: (h := tel.health()).is_armable and h.is_home_position_ok and h,
                       20.0, "armable")  # fmt: skip
        assert health.is_global_position_ok  # type: ignore[union-attr]
        params = par.get_all_params()
        assert len(params.int_params) + len(params.float_params) == PARAM_COUNT
        par.set_param_float("WPNAV_SPEED", 800.0)
        assert par.get_param_float("WPNAV_SPEED") == 800.0
        par.set_param_int("LAND_SPEED", 150)  # shorter landings keep the test quick
        par.set_param_int("RTL_LOIT_TIME", 1000)
        assert par.get_param_int("LAND_SPEED") == 150

        act.set_takeoff_altitude(10.0)
        act.arm()
        act.takeoff()
        wait(peer, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9700, 30.0)
        home = tel.home()
        assert math.dist((north(home.latitude_deg), east(home.longitude_deg)), (0, 0)) < 0.2
        lat, lon = latlon(-12.0, 8.0)
        act.goto_location(lat, lon, home.absolute_altitude_m + 14.0, 90.0)
        wait(peer, "GLOBAL_POSITION_INT", lambda m: math.dist(
            (north(m.lat / 1e7), east(m.lon / 1e7), m.relative_alt / 1000), (-12, 8, 14)
        ) < 0.5, 30.0)  # fmt: skip

        act.hold()  # native MAVSDK asks ArduPilot for BRAKE
        hb = wait(peer, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_BRAKE, 10.0)
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED

        lat0, lon0 = round(home.latitude_deg * 1e7), round(home.longitude_deg * 1e7)
        items = [MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                             lat0, lon0, home.absolute_altitude_m, 0)]  # fmt: skip
        for seq, (n, e) in enumerate(square(20.0), start=1):
            la, lo = latlon(n, e)
            items.append(MissionItem(seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                     M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 1.0, 0.0, 0.0,
                                     round(la * 1e7), round(lo * 1e7), 10.0, 0))  # fmt: skip
        raw.upload_mission(items)
        back = raw.download_mission()
        fields = ("seq", "frame", "command", "autocontinue", "param1", "param2", "param3",
                  "param4", "x", "y", "z", "mission_type")  # fmt: skip
        assert len(back) == len(items)
        for a, b in zip(items[1:], back[1:], strict=True):
            assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
        assert (back[0].x, back[0].y) == (lat0, lon0)  # item 0: home
        raw.start_mission()
        wait(peer, "HEARTBEAT", lambda m: m.custom_mode == M.COPTER_MODE_AUTO, 10.0)
        check_mission_flown(peer, 20.0, 4)
        until(raw.is_mission_finished, 10.0, "MAVSDK sees the mission finished")
        act.return_to_launch()
        check_rtl_landed(peer)
        until(lambda: not tel.armed(), 10.0, "MAVSDK sees the vehicle disarmed")
    finally:
        sdk.destroy()
