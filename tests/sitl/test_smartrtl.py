"""SmartRTL (mode 21): the recorded way back, retraced; its failsafe options and fallbacks."""

from __future__ import annotations

import math
import random
from collections.abc import Iterator, Sequence

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.autopilot import Target, Vec3
from sitl.copter import LandedState, Mode, Result
from sitl.smartrtl import SAVE_HZ, SIMPLIFY_EPSILON_SHARE, SIMPLIFY_EVERY, SmartPath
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
    zig_zag = [(5.0 * k, 3.0 * (-1) ** k, 0.0) for k in range(1, 4)]  # nothing to simplify
    texts = [path.sample(point, float(k)) for k, point in enumerate(zig_zag, start=1)]
    assert texts == [None, None, "SmartRTL deactivated: buffer full"]
    assert not path.active and path.pop() is None


HOME: Vec3 = (0.0, 0.0, 10.0)
EPSILON_M = SIMPLIFY_EPSILON_SHARE * 2.0  # at SRTL_ACCURACY 2 m


def offer(path: SmartPath, points: Sequence[Vec3], after_s: float = 0.0) -> list[str | None]:
    """Each point one second after the last (from `after_s`), so every one is sampled."""
    return [path.sample(point, after_s + k) for k, point in enumerate(points, start=1)]


def off_path_m(point: Vec3, polyline: Sequence[Vec3]) -> float:
    """Distance from `point` to the nearest leg of `polyline` [m]."""
    best = math.inf
    for a, b in zip(polyline, polyline[1:], strict=False):
        ab = [b[i] - a[i] for i in range(3)]
        length2 = sum(c * c for c in ab)
        t = 0.0 if length2 == 0.0 else sum((point[i] - a[i]) * ab[i] for i in range(3)) / length2
        foot = [a[i] + min(max(t, 0.0), 1.0) * ab[i] for i in range(3)]
        best = min(best, math.dist(point, foot))
    return best


def straight_leg(rng: random.Random, start: Vec3, step: Vec3, n: int) -> list[Vec3]:
    """`n` points `step` apart from `start`, each up to 0.3 m off the line (so all are kept)."""
    legs = []
    for k in range(1, n + 1):
        x, y, z = (a + k * d + (rng.uniform(-0.3, 0.3) if d == 0.0 else 0.0)
                   for a, d in zip(start, step, strict=True))  # fmt: skip
        legs.append((x, y, z))
    return legs


def survey_legs() -> dict[str, list[Vec3]]:
    rng = random.Random(3)
    east = straight_leg(rng, HOME, (2.0, 0.0, 0.0), 500)
    return {
        "straight 2 km": straight_leg(rng, HOME, (2.0, 0.0, 0.0), 1000),
        "L 1 km + 1 km": east + straight_leg(rng, (1000.0, 0.0, 10.0), (0.0, 2.0, 0.0), 500),
    }


@pytest.mark.parametrize("name", list(survey_legs()))
def test_straight_legs_are_simplified_and_never_fill_the_path(name: str) -> None:
    flown = survey_legs()[name]
    path = SmartPath()
    path.start(HOME, 2.0, 300, 0.0)
    assert set(offer(path, flown)) == {None} and path.active
    assert len(path.points) <= len(flown) // SIMPLIFY_EVERY + 3  # home, one per pass, a corner
    assert all(point in flown or point == HOME for point in path.points)
    assert max(off_path_m(point, path.points) for point in flown) <= EPSILON_M + 1e-9
    if name.startswith("L"):  # the corner stays
        assert off_path_m((1000.0, 0.0, 10.0), path.points) <= EPSILON_M + 0.3


def test_a_curve_keeps_every_dropped_point_within_epsilon() -> None:
    radius_m, step_rad = 250.0, 2.0 / 250.0  # an orbit flown at 2 m spacing, climbing 0.1 m a point
    flown = [(radius_m * math.sin(k * step_rad), radius_m * (1.0 - math.cos(k * step_rad)),
              10.0 + 0.1 * k) for k in range(1, 400)]  # fmt: skip
    path = SmartPath()
    path.start(HOME, 2.0, 300, 0.0)
    assert set(offer(path, flown)) == {None} and path.active
    assert len(path.points) < len(flown) / 5  # chords of 20 m and more
    errors = [off_path_m(point, path.points) for point in flown]
    assert max(errors) <= EPSILON_M + 1e-9


def test_the_way_home_after_simplification_runs_from_the_latest_point_to_home() -> None:
    flown = survey_legs()["L 1 km + 1 km"]
    path = SmartPath()
    path.start(HOME, 2.0, 300, 0.0)
    offer(path, flown)
    way_home = list(iter(path.pop, None))
    assert way_home[0] == flown[-1] and way_home[-1] == HOME and path.points == []


def test_a_full_path_is_simplified_before_it_is_given_up() -> None:
    path = SmartPath()
    path.start(HOME, 2.0, 10, 0.0)  # full long before the first regular pass
    flown = straight_leg(random.Random(5), HOME, (2.0, 0.0, 0.0), 40)
    assert set(offer(path, flown)) == {None} and path.active
    assert path.points[0] == HOME and path.points[-1] == flown[-1] and len(path.points) <= 10
    assert max(off_path_m(point, path.points) for point in flown) <= EPSILON_M + 1e-9


@pytest.mark.parametrize(("bump_m", "kept"), [(1.5, True), (0.9, False)])
def test_simplification_measures_in_3d(bump_m: float, kept: bool) -> None:
    path = SmartPath()
    path.start(HOME, 2.0, 10, 0.0)
    flown = [(2.0 * k, 0.0, 10.0 + (bump_m if k == 5 else 0.0)) for k in range(1, 11)]
    offer(path, flown)  # the tenth point fills the path: simplified
    assert (flown[4] in path.points) is kept  # right above the line: only 3-D sees it
    assert path.points[0] == HOME and path.points[-1] == flown[-1]
    assert kept or len(path.points) == 2


def test_a_random_path_that_cannot_be_simplified_still_fills_up() -> None:
    rng = random.Random(11)
    x, flown = 0.0, []
    for k in range(1, 400):  # a random zig-zag east: every point a corner, no loop
        x += rng.uniform(2.5, 6.0)
        flown.append((x, (-1) ** k * rng.uniform(2.0, 6.0), 10.0 + rng.uniform(-3.0, 3.0)))
    path = SmartPath()
    path.start(HOME, 2.0, 300, 0.0)
    texts = offer(path, flown)
    assert texts[:299] == [None] * 299 and texts[299] == "SmartRTL deactivated: buffer full"
    assert set(texts[300:]) == {None} and not path.active and path.pop() is None


def test_legs_that_cross_between_samples_are_pruned_when_the_path_is_full() -> None:
    """Fast flight (10 m between samples): no sample comes near the crossing, the legs do."""
    east = [(10.0 * k, 3.0 * (-1) ** k) for k in range(1, 11)]
    north = [(103.0, 12.0), (97.0, 22.0), (103.0, 32.0), (97.0, 42.0)]
    west = [(90.0, 50.0), (80.0, 44.0), (70.0, 50.0), (62.0, 44.0)]
    south = [(58.0, 35.0), (52.0, 25.0), (58.0, 15.0), (52.0, 5.0), (58.0, -5.0), (52.0, -15.0)]
    flown = [(x, y, 10.0) for x, y in east + north + west + south]  # zig-zags: nothing to simplify
    path = SmartPath()
    path.start(HOME, 2.0, 23, 0.0)
    offer(path, flown[:22])
    assert len(path.points) == 23  # full, and no sample was near an older leg
    assert offer(path, flown[22:], after_s=22.0) == [None, None] and path.active
    crossing = path.points[6]  # (52, 5)-(58, -5) crosses (50, -3)-(60, 3) at (55, 0)
    assert math.dist(crossing, (55.0, 0.0, 10.0)) < 1e-9
    assert path.points == [HOME, *flown[:5], crossing, *flown[-2:]]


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
