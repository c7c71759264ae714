"""The parameter set, its protocol (with packets lost on purpose) and its persistence."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.params import ParamTable, param_file
from sitl.params_default import USED
from sitl.vehicle_models import NANO, QUAD_1500
from tests.sitl.conftest import RunningFleet, start_fleet
from tests.sitl.lossy_peer import LossyPeer
from tests.sitl.mavlink_peer import MavlinkPeer

M = mavlink2


def test_the_table_is_arducopters() -> None:
    t = ParamTable(7, QUAD_1500)
    names = [p.name for p in t.items()]
    assert len(names) == len(set(names)) > 400 and names == sorted(names)
    assert USED <= set(names)
    for name in ("FRAME_CLASS", "FLTMODE1", "RC3_MIN", "SERVO4_FUNCTION", "SR0_POSITION",
                 "INS_ACCOFFS_X", "ATC_RAT_RLL_P", "COMPASS_DEV_ID", "BATT_MONITOR"):  # fmt: skip
        assert name in names
    assert t["SYSID_THISMAV"] == 7 and t["FS_GCS_ENABLE"] == 0 and t["BATT_FS_LOW_ACT"] == 0
    index, param = t.lookup("RTL_ALT")  # type: ignore[misc]
    assert t.lookup(index=index) == (index, param)
    assert t.set("RTL_ALT", 2499.6).value == 2500  # type: ignore[union-attr]
    assert t.set("RTL_ALT", 1e9).value == param.high  # type: ignore[union-attr]
    assert t.set("SYSID_THISMAV", 9).value == 7  # type: ignore[union-attr]
    assert t.set("NO_SUCH_PARAM", 1.0) is None
    assert ParamTable(1, NANO)["WPNAV_SPEED"] < t["WPNAV_SPEED"]  # the airframe's envelope


def test_values_persist_per_sysid(tmp_path: Path) -> None:
    a = ParamTable(3, QUAD_1500, tmp_path)
    a.set("WPNAV_SPEED", 700)
    a.set("FS_GCS_ENABLE", 1)
    text = param_file(tmp_path, 3).read_text()
    assert text == "FS_GCS_ENABLE 1\nWPNAV_SPEED 700\n"  # non-default values only
    assert ParamTable(3, QUAD_1500, tmp_path)["WPNAV_SPEED"] == 700
    assert ParamTable(4, QUAD_1500, tmp_path)["WPNAV_SPEED"] != 700
    param_file(tmp_path, 5).write_text("RTL_ALT 3000\nbroken line\nNOPE 1\n")
    assert ParamTable(5, QUAD_1500, tmp_path)["RTL_ALT"] == 3000


def download_all(peer: MavlinkPeer, addr: tuple[str, int], sysid: int, limit_s: float) -> dict:
    """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for whatever was lost."""
    peer.send(peer.mav.param_request_list_encode(sysid, 1), addr)
    got: dict[int, tuple[str, float]] = {}
    count = None
    deadline = time.monotonic() + limit_s
    quiet_since = time.monotonic()
    while time.monotonic() < deadline:
        msgs = [m for m in peer.recv_one() if m.get_type() == "PARAM_VALUE"]
        for m in msgs:
            count = m.param_count
            got[m.param_index] = (m.param_id, m.param_value)
        if msgs:
            quiet_since = time.monotonic()
        if count is not None and len(got) == count:
            break
        if count is None and time.monotonic() - quiet_since > 0.5:  # the request was lost
            peer.send(peer.mav.param_request_list_encode(sysid, 1), addr)
            quiet_since = time.monotonic()
        if count is not None and time.monotonic() - quiet_since > 0.3:
            for index in [i for i in range(count) if i not in got][:20]:
                peer.send(peer.mav.param_request_read_encode(sysid, 1, b"", index), addr)
            quiet_since = time.monotonic()
    assert count is not None and len(got) == count, f"{len(got)} of {count}"
    return got


def test_download_with_lost_packets(running: RunningFleet) -> None:
    lossy = LossyPeer(0.25, seed=3)
    try:
        addr = running.addr(2)
        got = download_all(lossy, addr, 2, 30.0)
        assert lossy.dropped_in > 50
        table = running.fleet.vehicles[1].params
        assert sorted(got) == list(range(len(table)))
        for index, (name, value) in got.items():
            param = table.lookup(index=index)[1]  # type: ignore[index]
            assert param.name == name and param.value == pytest.approx(value, rel=1e-6)
        assert got[table.lookup("SYSID_THISMAV")[0]][1] == 2  # type: ignore[index]
        pv = None
        for _attempt in range(20):  # a lost PARAM_SET or PARAM_VALUE is simply sent again
            lossy.send(lossy.mav.param_set_encode(2, 1, b"WPNAV_RADIUS", 150.0, 9), addr)
            try:
                pv = lossy.wait_for("PARAM_VALUE", 2, lambda m: m.param_id == "WPNAV_RADIUS",
                                    timeout_s=0.5)  # fmt: skip
                break
            except TimeoutError:
                continue
        assert pv is not None and pv.param_value == 150.0
    finally:
        lossy.close()


def test_set_values_survive_a_restart(tmp_path: Path) -> None:
    for round_trip in range(2):
        peer = MavlinkPeer()
        fleet = start_fleet(peer, vehicles=1)
        for vehicle in fleet.vehicles:
            vehicle.params.attach(tmp_path)
        thread = threading.Thread(target=fleet.run, daemon=True)
        thread.start()
        addr = ("127.0.0.1", fleet.config.base_port + 1)
        try:
            if round_trip == 0:
                peer.send(peer.mav.param_set_encode(1, 1, b"RTL_ALT", 2500.0, 6), addr)
            else:
                peer.send(peer.mav.param_request_read_encode(1, 1, b"RTL_ALT", -1), addr)
            pv = peer.wait_for("PARAM_VALUE", 1, lambda m: m.param_id == "RTL_ALT")
            assert pv.param_value == 2500.0
        finally:
            fleet.stop()
            thread.join(10.0)
            fleet.close()
            peer.close()
    assert (tmp_path / "sysid-1.parm").read_text() == "RTL_ALT 2500\n"
