"""The ArduCopter state machine flying one vehicle (no sockets)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from sitl.autopilot import Target
from sitl.copter import BOOT_S, LandedState, Mode, Result
from sitl.physics import World
from sitl.vehicle import SimVehicle
from sitl.vehicle_models import QUAD_1500

HZ = 240.0


class Sim:
    def __init__(self) -> None:
        self.world = World(HZ)
        self.v = SimVehicle(1, QUAD_1500, self.world, (3.0, 4.0, 0.0), 1.0 / HZ)
        self.t = 0.0
        self.run(BOOT_S + 0.05)  # arming is refused while the vehicle initialises

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * HZ)):
            self.v.control_step(self.t)
            self.world.step()
            self.t += 1.0 / HZ

    def run_until(self, cond, limit_s: float) -> float:
        start = self.t
        while not cond():
            assert self.t - start < limit_s, "condition not reached in time"
            self.run(0.1)
        return self.t - start

    def airborne(self, alt: float = 5.0) -> None:
        c = self.v.copter
        assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
        assert c.arm() is Result.ACCEPTED
        assert c.takeoff(alt) is Result.ACCEPTED
        self.run_until(lambda: c.landed is LandedState.IN_AIR, 8.0)


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim()
    yield s
    s.world.close()


def test_arming_rules(sim: Sim) -> None:
    c = sim.v.copter
    # ArduCopter answers a refused take-off, arm or mode change with MAV_RESULT_FAILED.
    assert c.takeoff(5.0) is Result.FAILED  # disarmed
    assert c.set_mode(Mode.LAND) is Result.ACCEPTED
    assert c.arm() is Result.FAILED  # not in LAND
    assert c.set_mode(Mode.AUTO) is Result.FAILED  # no mission
    assert c.set_mode(1) is Result.FAILED  # ACRO is not emulated
    assert c.set_mode(Mode.STABILIZE) is Result.ACCEPTED
    assert c.arm() is Result.ACCEPTED
    assert c.takeoff(5.0) is Result.FAILED  # not a take-off mode
    assert c.disarm() is Result.ACCEPTED
    texts = [text for _sev, text in c.texts]
    assert "Arm: Mode not armable" in texts and "Arming motors" in texts
    assert any("no such mode" in t for t in texts) and any("AUTO failed" in t for t in texts)


def test_arming_waits_for_boot_and_sets_home() -> None:
    world = World(HZ)
    try:
        v = SimVehicle(1, QUAD_1500, world, (3.0, 4.0, 0.0), 1.0 / HZ)
        c = v.copter
        c.update(v.state, 0.0, 1.0 / HZ)
        assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
        assert c.arm() is Result.TEMPORARILY_REJECTED  # initialising
        assert c.prearm_failure() == "PreArm: Initialising"
        c.set_home((50.0, 50.0, 0.0))
        c.update(v.state, BOOT_S, 1.0 / HZ)
        assert c.prearm_failure() is None
        assert c.arm() is Result.ACCEPTED
        assert c.home_enu == pytest.approx(
            (3.0, 4.0, 0.0), abs=0.05
        )  # home moves to the arming point
    finally:
        world.close()


def test_takeoff_hold_and_rules_in_the_air(sim: Sim) -> None:
    took = 0.0
    c = sim.v.copter
    c.set_mode(Mode.GUIDED)
    c.arm()
    c.takeoff(5.0)
    took = sim.run_until(lambda: c.landed is LandedState.IN_AIR, 8.0)
    assert took < 5.0
    sim.run(3.0)
    s = sim.v.state
    assert math.dist(s.position, (3.0, 4.0, 5.0)) < 0.15
    assert c.disarm() is Result.FAILED
    assert c.takeoff(8.0) is Result.FAILED  # already flying
    assert c.arm() is Result.ACCEPTED  # already armed


def test_setpoints_ignored_unless_flying_guided(sim: Sim) -> None:
    c = sim.v.copter
    c.set_mode(Mode.GUIDED)
    c.arm()
    assert not c.set_guided_target(Target(position=(0.0, 0.0, 5.0)))
    sim.run(1.0)
    assert sim.v.state.z < 0.05


def test_velocity_setpoint_times_out_to_a_hold(sim: Sim) -> None:
    sim.airborne()
    c = sim.v.copter
    assert c.set_guided_target(Target(velocity=(2.0, 0.0, 0.0)))
    sim.run(2.5)
    assert sim.v.state.vx > 1.5
    sim.run(3.5)  # no new set-point for > 3 s
    x = sim.v.state.x
    sim.run(3.0)
    assert abs(sim.v.state.vx) < 0.2 and abs(sim.v.state.x - x) < 1.0


def test_land_descends_and_disarms(sim: Sim) -> None:
    sim.airborne(6.0)
    c = sim.v.copter
    assert c.set_mode(Mode.LAND) is Result.ACCEPTED
    sim.run(2.0)
    assert sim.v.state.vz == pytest.approx(-0.5, abs=0.1)  # LAND_SPEED 50 cm/s below LAND_ALT_LOW
    took = sim.run_until(lambda: not c.armed, 20.0)
    assert 8.0 < took < 13.0  # 5 m left at 0.5 m/s, plus 0.5 s of landing detection
    assert c.landed is LandedState.ON_GROUND
    assert math.dist(sim.v.state.position, (3.0, 4.0, 0.0)) < 0.3


def test_rtl_climbs_returns_and_lands(sim: Sim) -> None:
    sim.airborne(5.0)
    c = sim.v.copter
    c.set_guided_target(Target(position=(23.0, 4.0, 5.0)))
    sim.run_until(lambda: sim.v.state.x > 22.5, 10.0)
    assert c.set_mode(Mode.RTL) is Result.ACCEPTED
    peak = 0.0
    while c.armed:
        assert sim.t < 90.0
        sim.run(0.1)
        peak = max(peak, sim.v.state.z)
    assert peak == pytest.approx(15.0, abs=0.5)  # RTL_ALT 1500 cm
    assert math.dist(sim.v.state.position, (3.0, 4.0, 0.0)) < 0.5


def test_low_battery_triggers_rtl(sim: Sim) -> None:
    sim.airborne(5.0)
    c = sim.v.copter
    c.params.set("BATT_FS_LOW_ACT", 2)
    c.params.set("BATT_LOW_MAH", 0.2 * QUAD_1500.battery.capacity_mah)
    sim.v.battery.consumed_mah = 0.9 * QUAD_1500.battery.capacity_mah
    sim.run(0.1)
    assert c.mode is Mode.RTL


def test_land_on_the_ground_disarms_at_once(sim: Sim) -> None:
    c = sim.v.copter
    assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED and c.arm() is Result.ACCEPTED
    assert c.set_mode(Mode.LAND) is Result.ACCEPTED
    sim.run(0.1)
    assert not c.armed  # the server's land_all relies on this (ArduCopter's LAND does it)


def test_takeoff_climbs_at_wpnav_speed_up(sim: Sim) -> None:
    c = sim.v.copter
    c.params.set("WPNAV_SPEED_UP", 100)  # 1 m/s
    assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED and c.arm() is Result.ACCEPTED
    assert c.takeoff(5.0) is Result.ACCEPTED
    sim.run(2.5)
    assert sim.v.state.vz == pytest.approx(1.0, abs=0.15)
    took = sim.run_until(lambda: c.landed is LandedState.IN_AIR, 10.0)
    assert 4.0 < took + 2.5 < 6.5  # 4.75 m at 1 m/s
