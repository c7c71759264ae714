"""The cascaded controller flying the real physics (PyBullet DIRECT, 240 Hz)."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pybullet as p
import pytest

from sitl.autopilot import Autopilot, Target, sqrt_controller
from sitl.physics import RigidState, World
from sitl.vehicle_models import MODELS, NANO, QUAD_1500, VehicleModel

HZ = 240.0


class Flight:
    """One vehicle hovering at 5 m, flown by the autopilot."""

    def __init__(self, model: VehicleModel) -> None:
        self.world = World(HZ)
        self.index = self.world.add_vehicle(model, (0.0, 0.0, 0.0))
        self.world.reset_vehicle(self.index, (0.0, 0.0, 5.0), motor_rpm=model.hover_rpm)
        self.autopilot = Autopilot(model, 1.0 / HZ)
        self.state: RigidState = self.world.state(self.index)

    def fly(self, target: Target, seconds: float) -> list[tuple[float, ...]]:
        """Samples (t, x, y, z, vx, vy, vz) every step."""
        out = []
        for k in range(round(seconds * HZ)):
            self.world.set_motor_speeds(self.index, self.autopilot.update(self.state, target))
            self.world.step()
            s = self.state
            out.append(((k + 1) / HZ, s.x, s.y, s.z, s.vx, s.vy, s.vz))
        return out


@pytest.fixture(params=["quad", "nano"])
def flight(request: pytest.FixtureRequest) -> Iterator[Flight]:
    f = Flight(MODELS[request.param])
    yield f
    f.world.close()


def settle_time(samples: list[tuple[float, ...]], error, tol: float) -> float:
    """Time after which error(sample) stays below tol until the end."""
    last_bad = 0.0
    for sample in samples:
        if error(sample) >= tol:
            last_bad = sample[0]
    return last_bad


def test_models_match_their_specs() -> None:
    assert QUAD_1500.thrust_to_weight == pytest.approx(2.0, rel=0.01)
    assert NANO.thrust_to_weight == pytest.approx(2.25, rel=0.01)
    assert NANO.mass_kg == 0.027 and NANO.kf == 3.16e-10 and NANO.km == 7.94e-12
    assert QUAD_1500.limits.max_speed_xy_mps >= 10.0


def test_sqrt_controller_is_linear_near_and_sqrt_far() -> None:
    assert sqrt_controller(0.5, 1.0, 3.0) == pytest.approx(0.5)
    assert sqrt_controller(-0.5, 1.0, 3.0) == pytest.approx(-0.5)
    assert sqrt_controller(20.0, 1.0, 3.0) == pytest.approx(math.sqrt(2 * 3.0 * 18.5))


def test_hover_holds_within_10cm(flight: Flight) -> None:
    """Knocked at start (3 deg roll, 0.1 m/s sideways and down), it holds within 0.1 m."""
    cid, uid = flight.world.client, flight.world.body_id(flight.index)
    q = p.getQuaternionFromEuler([math.radians(3.0), 0.0, 0.0])
    pos, _ = p.getBasePositionAndOrientation(uid, physicsClientId=cid)
    p.resetBasePositionAndOrientation(uid, pos, q, physicsClientId=cid)
    p.resetBaseVelocity(uid, [0.1, 0.0, -0.1], [0.0, 0.0, 0.0], physicsClientId=cid)
    samples = flight.fly(Target(position=(0.0, 0.0, 5.0)), 10.0)
    worst = max(math.dist(s[1:4], (0.0, 0.0, 5.0)) for s in samples)
    assert 0.0 < worst < 0.1
    assert math.dist(samples[-1][1:4], (0.0, 0.0, 5.0)) < 0.01


def test_horizontal_step_settles(flight: Flight) -> None:
    """A 10 m step settles within 0.3 m in 6 s, overshooting less than 0.3 m."""
    goal = (10.0, 0.0, 5.0)
    samples = flight.fly(Target(position=goal), 10.0)
    assert settle_time(samples, lambda s: math.dist(s[1:4], goal), 0.3) < 6.0
    assert max(s[1] for s in samples) < 10.3
    assert max(abs(s[3] - 5.0) for s in samples) < 0.3
    assert math.dist(samples[-1][1:4], goal) < 0.1


def test_velocity_command_reaches_5mps(flight: Flight) -> None:
    samples = flight.fly(Target(velocity=(0.0, 5.0, 0.0)), 6.0)
    late = [s for s in samples if s[0] >= 3.0]
    assert all(abs(s[5] - 5.0) < 0.5 for s in late)
    assert all(abs(s[4]) < 0.3 and abs(s[3] - 5.0) < 0.5 for s in samples)


def test_velocity_feed_forward_tracks_moving_point(flight: Flight) -> None:
    out = []
    for k in range(5 * 24):
        t = k / 24.0
        target = Target(position=(4.0 * t, 0.0, 5.0), velocity=(4.0, 0.0, 0.0))
        out.extend(flight.fly(target, 1.0 / 24.0))
        if t > 3.0:
            assert abs(flight.state.x - 4.0 * t) < 0.5


def test_altitude_step(flight: Flight) -> None:
    """5 m -> 10 m settles within 0.2 m in 6 s, overshooting less than 0.3 m."""
    goal = (0.0, 0.0, 10.0)
    samples = flight.fly(Target(position=goal), 8.0)
    assert settle_time(samples, lambda s: abs(s[3] - 10.0), 0.2) < 6.0
    assert max(s[3] for s in samples) < 10.3
    assert max(math.hypot(s[1], s[2]) for s in samples) < 0.1


def test_yaw_target_is_reached(flight: Flight) -> None:
    flight.fly(Target(position=(0.0, 0.0, 5.0), yaw=2.5), 5.0)
    assert flight.state.yaw == pytest.approx(2.5, abs=0.05)
    assert math.dist(flight.state.position, (0.0, 0.0, 5.0)) < 0.2
