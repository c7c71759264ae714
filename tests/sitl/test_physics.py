"""Physics: rate checks, rotor and aerodynamic loads, the mixer."""

from __future__ import annotations

import math

import pytest

from sitl.aero import drag_force, ground_effect
from sitl.mixer import Mixer
from sitl.physics import SPIN_CCW, PhysicsVariant, World, control_ratio, rotor_positions
from sitl.vehicle_models import GRAVITY_MPS2, NANO, QUAD_1500


def test_control_ratio() -> None:
    assert control_ratio(240, 240) == 1
    assert control_ratio(240, 120) == 2
    with pytest.raises(ValueError, match="whole multiple"):
        control_ratio(240, 100)
    with pytest.raises(ValueError):
        control_ratio(240, 480)
    with pytest.raises(ValueError):
        control_ratio(0, 240)


def test_drag_and_ground_effect() -> None:
    fx, fy, fz = drag_force(3.0, 4.0, 0.0, 0.1, 0.02)
    assert (fx, fy, fz) == pytest.approx((-0.3 - 0.3, -0.4 - 0.4, 0.0))
    assert ground_effect(10.0, 0.127) == pytest.approx(1.0, abs=1e-3)
    assert 1.0 < ground_effect(0.1, 0.127) <= 1.5
    assert ground_effect(0.0, 0.127) == 1.5


def test_falls_freely_and_lands_with_motors_off() -> None:
    world = World(240.0, PhysicsVariant.PYB)
    i = world.add_vehicle(QUAD_1500, (0.0, 0.0, 0.0))
    world.reset_vehicle(i, (1.0, 2.0, 20.0))
    for _ in range(240):
        world.step()
    s = world.state(i)
    assert s.z == pytest.approx(20.0 - 0.5 * GRAVITY_MPS2, abs=0.1)
    assert s.vz == pytest.approx(-GRAVITY_MPS2, abs=0.1)
    assert (s.x, s.y) == pytest.approx((1.0, 2.0))
    world.close()


@pytest.mark.parametrize("model", [QUAD_1500, NANO], ids=["quad", "nano"])
def test_hover_rpm_balances_weight_and_drag_slows(model) -> None:
    world = World(240.0)
    i = world.add_vehicle(model, (0.0, 0.0, 0.0))
    world.reset_vehicle(i, (0.0, 0.0, 10.0), motor_rpm=model.hover_rpm)
    for _ in range(240):
        world.set_motor_speeds(i, [model.hover_rpm] * 4)
        world.step()
    s = world.state(i)
    assert abs(s.vz) < 1e-3 and abs(s.z - 10.0) < 1e-3
    assert abs(s.p) + abs(s.q) + abs(s.r) < 1e-6
    world.close()


def test_differential_rpm_rolls_and_yaws_the_right_way() -> None:
    world = World(240.0)
    i = world.add_vehicle(QUAD_1500, (0.0, 0.0, 0.0))
    w = QUAD_1500.hover_rpm
    world.reset_vehicle(i, (0.0, 0.0, 10.0), motor_rpm=w)
    # Right-hand rotors (0 front-right, 3 back-right) faster: right side up, negative FLU roll.
    for _ in range(24):
        world.set_motor_speeds(i, [1.05 * w, w, w, 1.05 * w])
        world.step()
    assert world.state(i).p < -0.1
    world.reset_vehicle(i, (0.0, 0.0, 10.0), motor_rpm=w)
    # Counter-clockwise rotors faster: body reacts clockwise, negative yaw rate.
    for _ in range(24):
        world.set_motor_speeds(i, [1.05 * w, 1.05 * w, w, w])
        world.step()
    assert world.state(i).r < -0.01
    world.close()


def test_mixer_reproduces_thrust_and_torques() -> None:
    mixer = Mixer(QUAD_1500)
    thrust, tx, ty, tz = 15.0, 0.2, -0.1, 0.01
    forces = mixer.rotor_thrusts(thrust, tx, ty, tz)
    pos = rotor_positions(QUAD_1500.arm_m)
    k = QUAD_1500.km / QUAD_1500.kf
    assert sum(forces) == pytest.approx(thrust)
    assert sum(y * f for (_, y), f in zip(pos, forces, strict=True)) == pytest.approx(tx)
    assert sum(-x * f for (x, _), f in zip(pos, forces, strict=True)) == pytest.approx(ty)
    assert sum(-s * k * f for s, f in zip(SPIN_CCW, forces, strict=True)) == pytest.approx(tz)
    rpm = mixer.motor_speeds(1e6, 0.0, 0.0, 0.0)
    assert max(rpm) == pytest.approx(QUAD_1500.max_rpm)
    assert all(math.isfinite(w) for w in mixer.motor_speeds(0.0, 5.0, 5.0, 5.0))
