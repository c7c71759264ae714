"""The mission protocol (with packets lost on purpose) and AUTO flying it."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.auto import AutoMission
from sitl.copter import LandedState, Mode, Result
from sitl.fleet import DEFAULT_HOME
from sitl.frames import enu_to_geodetic
from sitl.mission import MissionItem, MissionStore
from sitl.mission_protocol import MissionProtocol
from tests.sitl.conftest import RunningFleet
from tests.sitl.lossy_peer import LossyPeer
from tests.sitl.mavlink_peer import MavlinkPeer
from tests.sitl.sim_harness import Sim
from tests.sitl.test_failsafe import square_fence

M = mavlink2
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MISSION = M.MAV_MISSION_TYPE_MISSION


def item(seq: int, command: int, east: float = 0.0, north: float = 0.0, alt: float = 0.0,
         p1: float = 0.0, p2: float = 0.0, here: bool = False) -> MissionItem:  # fmt: skip
    """A mission item `east`/`north` metres from the fleet's origin (or lat/lon 0 if `here`)."""
    lat, lon, _ = enu_to_geodetic(east, north, 0.0, DEFAULT_HOME)
    x, y = (0, 0) if here else (round(lat * 1e7), round(lon * 1e7))
    return MissionItem(seq, REL, command, 0, 1, p1, p2, 0.0, 0.0, x, y, alt)


def four_items() -> list[MissionItem]:
    return [
        item(0, M.MAV_CMD_NAV_WAYPOINT),
        item(1, M.MAV_CMD_NAV_WAYPOINT, 20.0, 0.0, 10.0, p1=1.0, p2=1.0),
        item(2, M.MAV_CMD_DO_CHANGE_SPEED, p1=1.0, p2=3.0, here=True),
        item(3, M.MAV_CMD_NAV_LOITER_TIME, 20.0, 20.0, 12.0, p1=2.0),
        item(4, M.MAV_CMD_NAV_WAYPOINT, 0.0, 20.0, 10.0),
    ]


class FakeWall:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_upload_retries_then_gives_up() -> None:
    sent: list[tuple[str, int]] = []
    wall = FakeWall()
    mav = M.MAVLink(None, 1, 1)
    proto = MissionProtocol(MissionStore(), mav, lambda m, _a: sent.append(_describe(m)),
                            lambda: item(0, M.MAV_CMD_NAV_WAYPOINT), lambda _t: None,
                            timeout_s=1.0, retries=3, wall=wall)  # fmt: skip
    peer = ("127.0.0.1", 1)
    gcs = M.MAVLink(None, 255, 190)
    proto.on_count(gcs.mission_count_encode(1, 1, 2, MISSION), peer)
    assert sent == [("MISSION_REQUEST_INT", 0)]
    for step in range(1, 4):
        wall.t = step * 1.01
        proto.service()
    assert sent[:3] == [("MISSION_REQUEST_INT", 0)] * 3
    assert sent[3] == ("MISSION_ACK", M.MAV_MISSION_OPERATION_CANCELLED)
    assert not proto.uploading
    sent.clear()
    proto.on_count(gcs.mission_count_encode(1, 1, 0, M.MAV_MISSION_TYPE_FENCE), peer)
    assert sent == [("MISSION_ACK", M.MAV_MISSION_ACCEPTED)]


def _describe(m: M.MAVLink_message) -> tuple[str, int]:
    return (m.get_type(), m.seq if m.get_type() == "MISSION_REQUEST_INT" else m.type)


def upload(peer: MavlinkPeer, addr: tuple[str, int], sysid: int, items: list[MissionItem],
           kind: int = MISSION, limit_s: float = 20.0) -> int:  # fmt: skip
    """Upload as a ground station does: answer every request, resend the count if unheard."""
    deadline = time.monotonic() + limit_s
    peer.send(peer.mav.mission_count_encode(sysid, 1, len(items), kind), addr)
    last = time.monotonic()
    while time.monotonic() < deadline:
        for m in peer.recv_one():
            if m.get_srcSystem() != sysid:
                continue
            if m.get_type() == "MISSION_REQUEST_INT" and m.mission_type == kind:
                peer.send(items[m.seq].encode_int(peer.mav, (sysid, 1)), addr)
                last = time.monotonic()
            elif m.get_type() == "MISSION_ACK" and m.mission_type == kind:
                return int(m.type)
        if time.monotonic() - last > 1.5:
            peer.send(peer.mav.mission_count_encode(sysid, 1, len(items), kind), addr)
            last = time.monotonic()
    raise TimeoutError("upload did not finish")


def download(peer: MavlinkPeer, addr: tuple[str, int], sysid: int, kind: int = MISSION,
             limit_s: float = 20.0) -> list[MissionItem]:  # fmt: skip
    """Download with a retry of whatever did not come back in 0.3 s."""
    deadline = time.monotonic() + limit_s
    count, got = None, {}
    asked = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() - asked > 0.3:
            asked = time.monotonic()
            if count is None:
                peer.send(peer.mav.mission_request_list_encode(sysid, 1, kind), addr)
            else:
                missing = [s for s in range(count) if s not in got]
                if not missing:
                    peer.send(peer.mav.mission_ack_encode(sysid, 1, 0, kind), addr)
                    return [got[s] for s in range(count)]
                peer.send(peer.mav.mission_request_int_encode(sysid, 1, missing[0], kind), addr)
        for m in peer.recv_one():
            if m.get_srcSystem() != sysid or getattr(m, "mission_type", kind) != kind:
                continue
            if m.get_type() == "MISSION_COUNT" and count is None:
                count = m.count
                asked = 0.0
            elif m.get_type() == "MISSION_ITEM_INT":
                got[m.seq] = MissionItem.from_message(m)
                asked = 0.0
    raise TimeoutError(f"download incomplete: {len(got)} of {count}")


def test_round_trip_with_lost_packets(running: RunningFleet) -> None:
    lossy = LossyPeer(0.2, seed=11)
    try:
        addr = running.addr(1)
        items = four_items()
        assert upload(lossy, addr, 1, items) == M.MAV_MISSION_ACCEPTED
        back = download(lossy, addr, 1)
        assert back[1:] == items[1:]
        home = back[0]
        assert (home.x, home.y) == pytest.approx((473977420, 85455940), abs=2)
        assert lossy.dropped_in + lossy.dropped_out > 0
        assert download(lossy, addr, 1) == back  # and again, unchanged
    finally:
        lossy.close()


def test_fence_rally_and_clear(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(2)
    for kind in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        t0 = time.monotonic()
        peer.send(peer.mav.mission_request_list_encode(2, 1, kind), addr)
        count = peer.wait_for("MISSION_COUNT", 2, lambda m, k=kind: m.mission_type == k)
        assert count.count == 0 and time.monotonic() - t0 < 1.0
    rally = [MissionItem(0, REL, M.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0, 473978000, 85456000,
                         15.0, M.MAV_MISSION_TYPE_RALLY)]  # fmt: skip
    assert upload(peer, addr, 2, rally, M.MAV_MISSION_TYPE_RALLY) == M.MAV_MISSION_ACCEPTED
    assert download(peer, addr, 2, M.MAV_MISSION_TYPE_RALLY) == rally
    fence = square_fence(20.0)
    assert upload(peer, addr, 2, fence, M.MAV_MISSION_TYPE_FENCE) == M.MAV_MISSION_ACCEPTED
    assert download(peer, addr, 2, M.MAV_MISSION_TYPE_FENCE) == fence
    shapes = running.fleet.vehicles[1].copter.failsafe.fence_shapes  # type: ignore[union-attr]
    assert [s.inclusion for s in shapes] == [True, False]  # the failsafe checks them
    assert upload(peer, addr, 2, four_items()) == M.MAV_MISSION_ACCEPTED
    peer.send(peer.mav.mission_set_current_encode(2, 1, 3), addr)
    cur = peer.wait_for("MISSION_CURRENT", 2, lambda m: m.seq == 3)
    assert cur.mission_state == M.MISSION_STATE_NOT_STARTED
    peer.send(peer.mav.mission_clear_all_encode(2, 1, M.MAV_MISSION_TYPE_ALL), addr)
    assert peer.wait_for("MISSION_ACK", 2).type == M.MAV_MISSION_ACCEPTED
    assert len(download(peer, addr, 2)) == 1  # home only
    assert download(peer, addr, 2, M.MAV_MISSION_TYPE_RALLY) == []
    assert running.fleet.vehicles[1].copter.failsafe.fence_shapes == []  # type: ignore[union-attr]


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim(spawn=(0.0, 0.0, 0.0))
    s.store = MissionStore()  # type: ignore[attr-defined]
    s.copter.auto = AutoMission(s.store, DEFAULT_HOME)  # type: ignore[attr-defined]
    yield s
    s.close()


def test_auto_flies_takeoff_waypoints_loiter_and_rtl(sim: Sim) -> None:
    c, auto = sim.copter, sim.copter.auto
    # home, take-off, then the four items shifted by one, then RTL.
    shifted = [replace(it, seq=it.seq + 1) for it in four_items()[1:]]
    items = [four_items()[0], item(1, M.MAV_CMD_NAV_TAKEOFF, alt=10.0, here=True), *shifted,
             item(6, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, here=True)]  # fmt: skip
    sim.store.replace(MISSION, items)  # type: ignore[attr-defined]
    assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED and c.arm() is Result.ACCEPTED
    sim.store.replace(MISSION, items[:1] + items[2:])  # type: ignore[attr-defined]
    assert c.set_mode(Mode.AUTO) is Result.FAILED  # armed on the ground, no take-off first
    assert "Auto: Missing Takeoff Cmd" in sim.texts()
    sim.store.replace(MISSION, items)  # type: ignore[attr-defined]
    assert c.set_mode(Mode.AUTO) is Result.ACCEPTED
    reached: list[tuple[int, float]] = []
    peak_speed, loiter_at = 0.0, None
    while c.armed:
        assert sim.t < 200.0
        sim.run(0.1)
        s = sim.v.state
        for seq in auto.reached:
            reached.append((seq, sim.t))
        auto.reached.clear()
        if auto.current == 5:
            peak_speed = max(peak_speed, math.hypot(s.vx, s.vy))
        if auto.current == 4 and loiter_at is None and reached and reached[-1][0] == 4:
            loiter_at = s.position
    assert [seq for seq, _t in reached] == [1, 2, 4, 5, 6]
    assert 2.0 < peak_speed < 3.3  # DO_CHANGE_SPEED 3 m/s from item 3 on
    times = dict(reached)
    assert times[4] - times[2] > 2.0  # LOITER_TIME holds 2 s after arriving
    assert math.dist(sim.v.state.position, (0.0, 0.0, 0.0)) < 0.5  # RTL landed at home
    assert c.landed is LandedState.ON_GROUND and auto.state == M.MISSION_STATE_COMPLETE


def test_auto_lands_on_a_land_item(sim: Sim) -> None:
    c, auto = sim.copter, sim.copter.auto
    sim.airborne(6.0)
    sim.store.replace(MISSION, [item(0, M.MAV_CMD_NAV_WAYPOINT),  # type: ignore[attr-defined]
                                item(1, M.MAV_CMD_NAV_WAYPOINT, 10.0, 5.0, 6.0),
                                item(2, M.MAV_CMD_NAV_LAND, 10.0, 5.0)])  # fmt: skip
    assert c.set_mode(Mode.AUTO) is Result.ACCEPTED
    sim.run_until(lambda: not c.armed, 80.0)
    assert math.dist(sim.v.state.position, (10.0, 5.0, 0.0)) < 0.5
    assert auto.reached[-1] == 2 and "Mission complete" in sim.texts()
