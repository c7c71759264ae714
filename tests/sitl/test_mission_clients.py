"""Mission round trips by MAVSDK, MAVProxy and pymavlink, 20 each, on one vehicle of three.

The three clients stay connected to vehicle 2's port the whole time and take turns;
missions differ in length from round to round, a fourth client downloads the mission
over and over meanwhile (an interleaved reader, as a second ground station re-syncing),
and pymavlink's link loses one packet in twenty both ways (retransmission and
duplicates). Every download must equal its upload (item 0 is home on ArduPilot).
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.bench import free_base_port
from sitl.mission import MissionItem
from tests.sitl.lossy_peer import LossyPeer
from tests.sitl.mavlink_peer import MavlinkPeer
from tests.sitl.test_clients import LAT0, LON0, MavProxy, latlon, read_wpl
from tests.sitl.test_mission import download, upload

pytestmark = pytest.mark.slow

M = mavlink2
ROUNDS = 20
VEHICLE = 2
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def mission(round_no: int, tool: int) -> list[MissionItem]:
    """Home, then 2..5 waypoints (by round), placed by tool and round so no two are alike."""
    items = [MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                         round(LAT0 * 1e7), round(LON0 * 1e7), 488.0)]  # fmt: skip
    for seq in range(1, 3 + round_no % 4):
        lat, lon = latlon(10.0 * seq + tool, 3.0 * round_no)
        x, y = round(lat * 1e7), round(lon * 1e7)
        items.append(MissionItem(seq, REL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, float(tool), 1.0, 0.0,
                                 0.0, x, y, 10.0 + round_no))  # fmt: skip
    return items


@pytest.fixture
def vehicle_port() -> Iterator[int]:
    base = free_base_port(3)
    cmd = [sys.executable, "-m", "sitl", "-n", "3", "--speedup", "4", "--base-port", str(base),
           "--no-gcs", "--out", "127.0.0.1:9", "--data-dir", "",
           "--log-level", "WARNING"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peer = MavlinkPeer(sysid=201)
    try:
        port = base + VEHICLE
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:  # heartbeat it until it answers
            peer.send(peer.mav.heartbeat_encode(M.MAV_TYPE_GCS, 0, 0, 0, 0), ("127.0.0.1", port))
            if any(m.get_type() == "HEARTBEAT" for m in peer.recv_one()):
                break
        else:
            pytest.fail("vehicle 2 did not come up")
        yield port
    finally:
        peer.close()
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def write_wpl(path: Path, items: list[MissionItem]) -> None:
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append(f"{it.seq}\t{it.current}\t{it.frame}\t{it.command}\t{it.param1:g}\t{it.param2:g}\t0\t0\t"
                     f"{it.x * 1e-7:.7f}\t{it.y * 1e-7:.7f}\t{it.z:.6f}\t1")  # fmt: skip
    path.write_text("\n".join(lines) + "\n")


def test_mission_round_trips_by_three_clients_20_times_each(
    vehicle_port: int, tmp_path: Path
) -> None:
    mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK-Python is not installed")
    from mavsdk.plugins.mission_raw import MissionItem as SdkItem
    from mavsdk.plugins.mission_raw import MissionRaw

    addr = ("127.0.0.1", vehicle_port)
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    mp = MavProxy(vehicle_port, tmp_path, target=VEHICLE)
    lossy = LossyPeer(0.05, seed=5, sysid=202)
    reader = MavlinkPeer(sysid=203)
    stop = threading.Event()
    reads: list[int] = []

    def keep_reading() -> None:
        while not stop.is_set():
            reads.append(read_once(reader, addr))
            time.sleep(0.05)

    thread = threading.Thread(target=keep_reading, daemon=True)
    fields = ("seq", "frame", "command", "param1", "param2", "x", "y", "z")
    try:
        assert int(sdk.add_any_connection(f"udpout://127.0.0.1:{vehicle_port}")) == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == VEHICLE  # its own port only
        raw = MissionRaw(system)
        mp.wait_output("Received ", 30.0)  # MAVProxy has the parameters: it is up
        thread.start()
        t0 = time.monotonic()
        spent = {"mavsdk": 0.0, "mavproxy": 0.0, "pymavlink": 0.0}
        cancelled = 0
        for r in range(ROUNDS):
            t = time.monotonic()
            # MAVSDK (native MissionRaw)
            items = mission(r, 1)
            raw.upload_mission([SdkItem(i.seq, i.frame, i.command, i.current, i.autocontinue,
                                        i.param1, i.param2, i.param3, i.param4, i.x, i.y, i.z,
                                        0) for i in items])  # fmt: skip
            back = raw.download_mission()
            assert len(back) == len(items), (r, "mavsdk")
            assert [[getattr(b, f) for f in fields] for b in back[1:]] == [
                [getattr(i, f) for f in fields] for i in items[1:]
            ], (r, "mavsdk")
            spent["mavsdk"] += time.monotonic() - t
            t = time.monotonic()
            # MAVProxy (wp load / wp save, QGC WPL files)
            items = mission(r, 2)
            write_wpl(tmp_path / "up.txt", items)
            sent = f"Sent all {len(items)} waypoints"
            times = mp.output().count(sent) + 1
            mp.send(f"wp load {tmp_path / 'up.txt'}")
            mp.wait_output(sent, 20.0, times=times)
            down = tmp_path / f"down-{r}.txt"
            mp.send(f"wp save {down}")  # downloads, then writes the file
            mp.wait_output(f"Saved {len(items)} waypoints to {down}", 20.0)
            rows = read_wpl(down)
            assert len(rows) == len(items), (r, "mavproxy")
            for it, (command, lat, lon, alt) in zip(items[1:], rows[1:], strict=True):
                assert command == it.command and alt == pytest.approx(it.z, abs=1e-4)
                # MAVProxy keeps degrees as float32 (about 1e-6 deg at 47 deg)
                assert (lat, lon) == pytest.approx((it.x * 1e-7, it.y * 1e-7), abs=1e-6)
            spent["mavproxy"] += time.monotonic() - t
            t = time.monotonic()
            # pymavlink over a lossy link
            items = mission(r, 3)
            result = upload(lossy, addr, VEHICLE, items)
            for _ in range(3):  # losses both ways can outlast the vehicle's 5 requests
                if result != M.MAV_MISSION_OPERATION_CANCELLED:
                    break
                cancelled += 1
                result = upload(lossy, addr, VEHICLE, items)
            assert result == M.MAV_MISSION_ACCEPTED, r
            back_items = download(lossy, addr, VEHICLE)
            assert back_items[1:] == items[1:], (r, "pymavlink")
            spent["pymavlink"] += time.monotonic() - t
        elapsed = time.monotonic() - t0
    finally:
        stop.set()
        if thread.is_alive():
            thread.join(10.0)
        sdk.destroy()
        mp.close()
        lossy.close()
        reader.close()
    assert lossy.dropped_in + lossy.dropped_out > 0
    done = [n for n in reads if n >= 0]
    print(
        f"{3 * ROUNDS} round trips in {elapsed:.1f} s ({spent}), {cancelled} lossy uploads "
        f"timed out and redone, {len(done)} interleaved downloads, {reads.count(-1)} "
        "restarted (the mission changed under them)"
    )
    assert len(done) > ROUNDS  # the reader was served all along
    # whole lists only (1: home only, before the first upload)
    assert set(done) <= {1} | {len(mission(r, 1)) for r in range(4)}


def read_once(peer: MavlinkPeer, addr: tuple[str, int], limit_s: float = 3.0) -> int:
    """Download the mission once; its length, or -1 when the vehicle said the list changed
    under the download (an item past the new end: MAV_MISSION_INVALID_SEQUENCE) or the wait
    ran out."""
    try:
        got = download_or_nak(peer, addr, limit_s)
    except TimeoutError:
        return -1
    return -1 if got is None else len(got)


def download_or_nak(peer: MavlinkPeer, addr: tuple[str, int], limit_s: float) -> list[int] | None:
    """Sequence numbers downloaded, in order; None on a MISSION_ACK that refuses a request."""
    deadline = time.monotonic() + limit_s
    count: int | None = None
    got: list[int] = []
    peer.send(peer.mav.mission_request_list_encode(VEHICLE, 1, 0), addr)
    asked = time.monotonic()
    while time.monotonic() < deadline:
        for m in peer.recv_one():
            if m.get_srcSystem() != VEHICLE:
                continue
            if m.get_type() == "MISSION_COUNT" and count is None:
                count = m.count
            elif m.get_type() == "MISSION_ITEM_INT" and m.seq == len(got):
                got.append(m.seq)
            elif m.get_type() == "MISSION_ACK" and m.type != M.MAV_MISSION_ACCEPTED:
                return None
            else:
                continue
            if count is not None and len(got) == count:
                peer.send(peer.mav.mission_ack_encode(VEHICLE, 1, 0, 0), addr)
                return got
            peer.send(peer.mav.mission_request_int_encode(VEHICLE, 1, len(got), 0), addr)
            asked = time.monotonic()
        if time.monotonic() - asked > 0.3:  # lost: ask again
            if count is None:
                peer.send(peer.mav.mission_request_list_encode(VEHICLE, 1, 0), addr)
            else:
                peer.send(peer.mav.mission_request_int_encode(VEHICLE, 1, len(got), 0), addr)
            asked = time.monotonic()
    raise TimeoutError("download incomplete")
