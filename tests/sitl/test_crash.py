"""Crashes from PyBullet contacts: a collision or a hard touchdown disarms, is counted, is told."""

from __future__ import annotations

from collections.abc import Iterator

import pybullet as p
import pytest

from sitl.autopilot import Target
from sitl.copter import BOOT_S, CRASH_TOUCHDOWN_MPS, Copter, LandedState, Mode, Result, Severity
from sitl.physics import Contact, World
from sitl.vehicle import SimVehicle
from sitl.vehicle_models import QUAD_1500
from tests.sitl.sim_harness import HZ, Sim


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim()
    yield s
    s.close()


def record_contacts(copter: Copter) -> list[Contact]:
    """Every contact the vehicle is told of, passed on unchanged."""
    seen: list[Contact] = []
    tell = copter.contact

    def spy(contact: Contact) -> None:
        seen.append(contact)
        tell(contact)

    copter.contact = spy  # type: ignore[method-assign]
    return seen


def crash_texts(copter: Copter) -> list[tuple[Severity, str]]:
    return [(sev, text) for sev, text in copter.texts if text.startswith("Crash:")]


def test_a_normal_landing_touches_the_ground_without_a_crash(sim: Sim) -> None:
    c = sim.copter
    seen = record_contacts(c)
    sim.airborne(4.0)
    assert c.set_mode(Mode.LAND) is Result.ACCEPTED
    sim.run_until(lambda: not c.armed, 30.0)
    touchdowns = [k for k in seen if k.other is None]
    assert touchdowns, "the landing was never seen as a ground contact"
    land_speed = c.params["LAND_SPEED"] / 100.0
    assert max(k.speed_mps for k in touchdowns) < 2.0 * land_speed
    assert not c.crashed and c.crashes == 0 and not crash_texts(c)
    assert "Disarming motors (landed)" in sim.texts()
    assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
    assert c.arm() is Result.ACCEPTED  # no crash holds it on the ground


def test_hitting_the_ground_too_fast_is_a_crash(sim: Sim) -> None:
    c = sim.copter
    seen = record_contacts(c)
    sim.airborne(1.0)
    body = sim.world.body_id(sim.v.index)
    p.resetBaseVelocity(body, [0.0, 0.0, -8.0], [0.0, 0.0, 0.0],
                        physicsClientId=sim.world.client)  # fmt: skip
    sim.run_until(lambda: not c.armed, 2.0)
    assert c.crashed and c.crashes == 1
    assert crash_texts(c) == [(Severity.EMERGENCY, "Crash: Disarming")]
    hardest = max(k.speed_mps for k in seen if k.other is None)
    assert hardest > CRASH_TOUCHDOWN_MPS
    assert c.landed is LandedState.ON_GROUND
    assert c.arm() is Result.FAILED and "PreArm: Crashed; disarm to reset" in sim.texts()


def test_a_disarmed_vehicle_dropped_on_the_ground_is_no_crash(sim: Sim) -> None:
    c = sim.copter
    sim.world.reset_vehicle(sim.v.index, (3.0, 4.0, 2.0))
    seen = record_contacts(c)
    sim.run(1.5)
    assert any(k.other is None and k.speed_mps > CRASH_TOUCHDOWN_MPS for k in seen)
    assert not c.crashed and c.crashes == 0 and not crash_texts(c)


class Pair:
    """Two vehicles in one world, stepped by hand."""

    def __init__(self, gap_m: float) -> None:
        self.world = World(HZ)
        self.a = SimVehicle(1, QUAD_1500, self.world, (0.0, 0.0, 0.0), 1.0 / HZ)
        self.b = SimVehicle(2, QUAD_1500, self.world, (gap_m, 0.0, 0.0), 1.0 / HZ)
        self.t = 0.0
        self.run(BOOT_S + 0.05)

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds * HZ)):
            self.a.control_step(self.t)
            self.b.control_step(self.t)
            self.world.step()
            self.t += 1.0 / HZ

    def run_until(self, cond: object, limit_s: float) -> None:
        start = self.t
        while not cond():  # type: ignore[operator]
            assert self.t - start < limit_s, "condition not reached in time"
            self.run(0.1)


@pytest.fixture
def pair() -> Iterator[Pair]:
    two = Pair(8.0)
    yield two
    two.world.close()


def test_two_vehicles_that_collide_both_crash(pair: Pair) -> None:
    a, b = pair.a.copter, pair.b.copter
    for c in (a, b):
        assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
        assert c.arm() is Result.ACCEPTED
        assert c.takeoff(3.0) is Result.ACCEPTED
    pair.run_until(lambda: a.landed is b.landed is LandedState.IN_AIR, 10.0)
    assert not a.crashed and not b.crashed  # flying 8 m apart touches nothing
    # head-on, each aiming past the other's start
    assert a.set_guided_target(Target(position=(16.0, 0.0, 3.0)))
    assert b.set_guided_target(Target(position=(-8.0, 0.0, 3.0)))
    pair.run_until(lambda: not a.armed and not b.armed, 10.0)
    for c in (a, b):
        assert c.crashed and c.crashes == 1
        assert crash_texts(c) == [(Severity.EMERGENCY, "Crash: Disarming")]
        assert any(t.startswith("Disarming motors (crash: collision") for _s, t in c.texts)


def test_vehicles_passing_each_other_clear_do_not_crash(pair: Pair) -> None:
    a, b = pair.a.copter, pair.b.copter
    for c, alt in ((a, 3.0), (b, 6.0)):
        assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
        assert c.arm() is Result.ACCEPTED
        assert c.takeoff(alt) is Result.ACCEPTED
    pair.run_until(lambda: a.landed is b.landed is LandedState.IN_AIR, 10.0)
    assert a.set_guided_target(Target(position=(16.0, 0.0, 3.0)))
    assert b.set_guided_target(Target(position=(-8.0, 0.0, 6.0)))
    pair.run_until(lambda: pair.a.state.x > 12.0 and pair.b.state.x < -4.0, 20.0)
    assert a.armed and b.armed and a.crashes == b.crashes == 0


def test_fs_crash_check_0_turns_the_crash_checks_off(pair: Pair) -> None:
    a, b = pair.a.copter, pair.b.copter
    for c in (a, b):
        c.params.set("FS_CRASH_CHECK", 0)
        assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED
        assert c.arm() is Result.ACCEPTED
        assert c.takeoff(3.0) is Result.ACCEPTED
    seen = record_contacts(a)
    pair.run_until(lambda: a.landed is b.landed is LandedState.IN_AIR, 10.0)
    assert a.set_guided_target(Target(position=(16.0, 0.0, 3.0)))
    assert b.set_guided_target(Target(position=(-8.0, 0.0, 3.0)))
    pair.run_until(lambda: any(k.other is not None for k in seen), 10.0)  # they did touch
    pair.run(1.0)
    assert a.armed and b.armed and a.crashes == b.crashes == 0
