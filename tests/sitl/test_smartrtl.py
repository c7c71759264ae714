"""SmartRTL (mode 21): the recorded way back, retraced; its failsafe options and fallbacks."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.autopilot import Target
from sitl.copter import LandedState, Mode, Result
from sitl.smartrtl import SAVE_HZ, SmartPath
from tests.sitl.sim_harness import Sim
from tests.sitl.test_failsafe import heartbeats_from


def test_smart_rtl_is_ardupilots_mode_21() -> None:
    assert Mode.SMART_RTL == M.COPTER_MODE_SMART_RTL == 21


def test_points_are_kept_every_accuracy_metres_at_the_sampling_rate() -> None:
    path = SmartPath()
    path.start((0.0, 0.0, 0.0), 2.0, 300, 0.0)
    t = 0.0
    for k in range(1, 200):  # 1 m/s east, offered at 240 Hz for 0.8 s
        t = k / 240.0
        path.sample((t, 0.0, 0.0), t)
    assert path.points == [(0.0, 0.0, 0.0)]  # not yet 2 m out
    for k in range(200, 1200):
        t = k / 240.0
        path.sample((t, 0.0, 0.0), t)
    xs = [p[0] for p in path.points]
    assert xs[0] == 0.0 and all(b - a >= 2.0 for a, b in zip(xs, xs[1:], strict=False))
    assert all(b - a <= 2.0 + 1.0 / SAVE_HZ + 1e-9 for a, b in zip(xs, xs[1:], strict=False))


def test_a_loop_back_to_an_older_point_is_cut() -> None:
    path = SmartPath()
    path.start((0.0, 0.0, 0.0), 2.0, 300, 0.0)
    square = [(10.0, 0.0, 5.0), (20.0, 0.0, 5.0), (20.0, 10.0, 5.0), (10.0, 10.0, 5.0),
              (10.0, 0.5, 5.0), (10.0, -10.0, 5.0)]  # fmt: skip
    for k, point in enumerate(square):
        path.sample(point, float(k))
    assert path.points == [(0.0, 0.0, 0.0), (10.0, 0.0, 5.0), (10.0, -10.0, 5.0)]


def test_a_full_path_is_given_up() -> None:
    path = SmartPath()
    path.start((0.0, 0.0, 0.0), 2.0, 3, 0.0)
    texts = [path.sample((5.0 * k, 0.0, 0.0), float(k)) for k in range(1, 4)]
    assert texts == [None, None, "SmartRTL deactivated: buffer full"]
    assert not path.active and path.pop() is None


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim(spawn=(0.0, 0.0, 0.0))
    yield s
    s.close()


def fly_the_l(sim: Sim) -> None:
    """Out east 30 m, then north 30 m, 6 m up."""
    c = sim.copter
    sim.airborne(6.0)
    for corner in ((30.0, 0.0, 6.0), (30.0, 30.0, 6.0)):
        assert c.set_guided_target(Target(position=corner))
        sim.run_until(lambda p=corner: math.dist(sim.v.state.position, p) < 0.5, 40.0)


def test_smart_rtl_retraces_the_way_out_and_lands_at_home(sim: Sim) -> None:
    c = sim.copter
    fly_the_l(sim)
    assert c.set_mode(Mode.SMART_RTL) is Result.ACCEPTED
    off_path, near_corner = 0.0, math.inf
    while c.armed:
        assert sim.t < 200.0, "SmartRTL did not land"
        sim.run(0.1)
        x, y, _z = sim.v.state.position
        off_path = max(off_path, min(abs(x - 30.0), abs(y)))  # distance from the L's legs
        near_corner = min(near_corner, math.hypot(x - 30.0, y))
    assert near_corner < 2.5  # came back by the corner, not straight home as RTL does
    assert off_path < 3.5  # corners cut by WPNAV_RADIUS only (RTL flies 21 m off, diagonally)
    assert math.hypot(*sim.v.state.position[:2]) < 0.5
    assert c.landed is LandedState.ON_GROUND and not c.crashed
    assert "Disarming motors (landed)" in sim.texts()


def test_smart_rtl_needs_a_path(sim: Sim) -> None:
    c = sim.copter
    assert c.set_mode(Mode.SMART_RTL) is Result.FAILED  # disarmed: nothing recorded
    assert "Mode change to SMART_RTL failed: no SmartRTL path" in sim.texts()
    c.params.set("SRTL_POINTS", 0)  # SmartRTL off
    sim.airborne(4.0)
    assert c.set_mode(Mode.SMART_RTL) is Result.FAILED and c.mode is Mode.GUIDED


@pytest.mark.parametrize(("points", "expected"), [(300, Mode.SMART_RTL), (0, Mode.RTL)])
def test_gcs_failsafe_smart_rtl_or_rtl(sim: Sim, points: int, expected: Mode) -> None:
    c = sim.copter
    c.params.set("FS_GCS_ENABLE", 3)  # SmartRTL or RTL
    c.params.set("SRTL_POINTS", points)
    heartbeats_from(sim, 255)
    sim.airborne(4.0)
    assert c.set_guided_target(Target(position=(15.0, 0.0, 4.0)))
    sim.run(6.0)
    sim.every = None
    sim.run_until(lambda: c.mode is not Mode.GUIDED, 10.0)
    assert c.mode is expected and c.failsafe.gcs
    sim.run_until(lambda: not c.armed, 90.0)
    assert math.hypot(*sim.v.state.position[:2]) < 0.5


def test_battery_failsafe_smart_rtl_or_land(sim: Sim) -> None:
    c = sim.copter
    c.params.set("BATT_FS_LOW_ACT", 4)  # SmartRTL or Land
    c.params.set("SRTL_POINTS", 0)
    sim.airborne(4.0)
    c.params.set("BATT_LOW_VOLT", 100.0)
    sim.run_until(lambda: c.mode is not Mode.GUIDED, 30.0)
    assert c.mode is Mode.LAND  # no path: the fallback
