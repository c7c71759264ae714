"""WPNAV_ACCEL limits how fast GUIDED and AUTO flight changes its horizontal velocity."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.auto import AutoMission
from sitl.autopilot import Target
from sitl.copter import Mode, Result
from sitl.fleet import DEFAULT_HOME
from sitl.mission import MissionStore
from tests.sitl.sim_harness import HZ, Sim
from tests.sitl.test_mission import item

SPEED_MPS = 5.0
"""WPNAV_SPEED of these flights."""


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim()
    yield s
    s.close()


def speed_xy(sim: Sim) -> float:
    s = sim.v.state
    return math.hypot(s.vx, s.vy)


def time_to_speed(
    sim: Sim, speed: float, limit_s: float, target: Target | None = None
) -> float:
    """Sim seconds until the horizontal speed first reaches `speed` [m/s]; `target` is sent
    again every step, as a ground station streams velocity set-points (GUID_TIMEOUT)."""
    start = sim.t
    while speed_xy(sim) < speed:
        assert sim.t - start < limit_s, f"{speed} m/s not reached in {limit_s} s"
        if target is not None:
            assert sim.copter.set_guided_target(target)
        sim.run(4.0 / HZ)
    return sim.t - start


def accelerate(accel_cms2: float, command: str) -> float:
    """From a hover, the time a guided command takes to reach 90 % of WPNAV_SPEED [s]."""
    sim = Sim()
    try:
        c = sim.copter
        c.params.set("WPNAV_SPEED", SPEED_MPS * 100.0)
        c.params.set("WPNAV_ACCEL", accel_cms2)
        sim.airborne(5.0)
        sim.run(3.0)  # settled
        assert speed_xy(sim) < 0.1
        x, y, z = sim.v.state.position
        if command == "position":
            target = Target(position=(x + 80.0, y, z))
        else:
            target = Target(velocity=(SPEED_MPS, 0.0, 0.0))
        assert c.set_guided_target(target)
        return time_to_speed(sim, 0.9 * SPEED_MPS, 20.0, target)
    finally:
        sim.close()


@pytest.mark.parametrize("command", ["position", "velocity"])
def test_wpnav_accel_sets_the_time_to_reach_speed(command: str) -> None:
    slow, fast = accelerate(100.0, command), accelerate(250.0, command)
    # a ramp at WPNAV_ACCEL, then the velocity loop's lag (the same for both)
    expected_gap = 0.9 * SPEED_MPS * (1.0 / 1.0 - 1.0 / 2.5)
    assert slow - fast == pytest.approx(expected_gap, abs=0.35)
    assert slow == pytest.approx(0.9 * SPEED_MPS / 1.0, abs=0.6)
    assert fast == pytest.approx(0.9 * SPEED_MPS / 2.5, abs=0.6)


def test_wpnav_accel_also_brakes_a_guided_point(sim: Sim) -> None:
    c = sim.copter
    c.params.set("WPNAV_SPEED", SPEED_MPS * 100.0)
    c.params.set("WPNAV_ACCEL", 100.0)
    sim.airborne(5.0)
    x, y, z = sim.v.state.position
    assert c.set_guided_target(Target(position=(x + 40.0, y, z)))
    time_to_speed(sim, 0.95 * SPEED_MPS, 20.0)
    # braking at 1 m/s^2 from 5 m/s takes 12.5 m: the vehicle is still at speed 15 m out
    while sim.v.state.x < x + 40.0 - 15.0:
        sim.run(4.0 / HZ)
    assert speed_xy(sim) > 0.8 * SPEED_MPS
    start = sim.t
    while math.dist(sim.v.state.position, (x + 40.0, y, z)) > 0.3 or speed_xy(sim) > 0.1:
        assert sim.t - start < 30.0
        sim.run(4.0 / HZ)
    assert sim.v.state.x < x + 40.0 + 0.3  # no overshoot past the point


def test_auto_legs_accelerate_at_wpnav_accel() -> None:
    sim = Sim(spawn=(0.0, 0.0, 0.0))
    try:
        store = MissionStore()
        c = sim.copter
        c.auto = AutoMission(store, DEFAULT_HOME)
        c.params.set("WPNAV_SPEED", SPEED_MPS * 100.0)
        c.params.set("WPNAV_ACCEL", 100.0)
        sim.airborne(5.0)
        sim.run(3.0)
        store.replace(M.MAV_MISSION_TYPE_MISSION, [
            item(0, M.MAV_CMD_NAV_WAYPOINT), item(1, M.MAV_CMD_NAV_WAYPOINT, 60.0, 0.0, 5.0),
        ])  # fmt: skip
        assert c.set_mode(Mode.AUTO) is Result.ACCEPTED
        elapsed = time_to_speed(sim, 0.9 * SPEED_MPS, 20.0)
        assert elapsed == pytest.approx(0.9 * SPEED_MPS / 1.0, abs=0.6)
    finally:
        sim.close()
