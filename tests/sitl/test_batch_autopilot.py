"""The vectorised cascade equals the per-vehicle controller, step after step."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np
import pytest

from sitl.autopilot import Autopilot, Target
from sitl.batch_autopilot import BatchAutopilot, TargetArrays, state_matrix
from sitl.mixer import Mixer
from sitl.physics import RigidState, _quat_to_rot
from sitl.vehicle_models import MODELS


def random_state(rng: random.Random) -> RigidState:
    s = RigidState()
    s.x, s.y, s.z = (rng.uniform(-50, 50) for _ in range(3))
    s.vx, s.vy, s.vz = (rng.uniform(-8, 8) for _ in range(3))
    s.p, s.q, s.r = (rng.uniform(-3, 3) for _ in range(3))
    q = [rng.gauss(0, 1) for _ in range(3)] + [rng.gauss(0, 1) + 3.0]
    n = math.sqrt(sum(c * c for c in q))
    s.qx, s.qy, s.qz, s.qw = (c / n for c in q)
    s.rot = _quat_to_rot(s.qx, s.qy, s.qz, s.qw)
    return s


def random_target(rng: random.Random, accel_rng: random.Random) -> Target:
    def maybe(make, r=rng):  # about a third of the fields absent, as the state machine sends them
        return None if r.random() < 0.35 else make()

    return Target(
        position=maybe(lambda: tuple(rng.uniform(-60, 60) for _ in range(3))),
        velocity=maybe(lambda: tuple(rng.uniform(-15, 15) for _ in range(3))),
        yaw=maybe(lambda: rng.uniform(-4, 4)),
        yaw_rate=maybe(lambda: rng.uniform(-1, 1)),
        max_speed_xy=maybe(lambda: rng.uniform(0.5, 20)),
        max_accel_xy=maybe(lambda: accel_rng.uniform(0.3, 6), accel_rng),
    )


@pytest.mark.parametrize("model", sorted(MODELS))
def test_batch_equals_per_vehicle_on_random_states(model: str) -> None:
    rng, accel_rng = random.Random(8), random.Random(9)  # limits drawn apart from the rest
    n, dt = 40, 1.0 / 120.0
    scalar = [Autopilot(MODELS[model], dt) for _ in range(n)]
    batch = BatchAutopilot(MODELS[model], n, dt)
    for step in range(30):
        if step == 12:  # a re-engaged vehicle starts again from clear integrators
            scalar[3].reset(0.5)
            batch.reset(3, 0.5)
        states = [random_state(rng) for _ in range(n)]
        targets = [random_target(rng, accel_rng) for _ in range(n)]
        rows = [ap.update(s, t) for ap, s, t in zip(scalar, states, targets, strict=True)]
        expected = np.array(rows).T
        got = batch.update(state_matrix(states), TargetArrays.from_targets(targets))
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-6)
        sp = np.array([ap.yaw_setpoint for ap in scalar])
        np.testing.assert_allclose(batch.yaw_sp, sp, rtol=1e-12, atol=1e-12)
    # the random draws reached every branch that differs between vehicles
    assert len({tuple(np.round(c, 6)) for c in expected.T}) == n


def test_saturated_mixer_gives_up_yaw_first() -> None:
    model = MODELS["quad"]
    batch = BatchAutopilot(model, 2, 1.0 / 240.0)
    ap = Autopilot(model, 1.0 / 240.0)
    s = RigidState()
    s.r = -20.0  # a large yaw-rate error: yaw torque would drive motors past their limits
    t = Target(position=(0.0, 0.0, 30.0), yaw=3.0)
    got = batch.update(state_matrix([s, s]), TargetArrays.from_targets([t, t]))
    np.testing.assert_allclose(got[:, 0], ap.update(s, t), rtol=1e-9)
    assert got.max() <= model.max_rpm + 1e-6 and got.min() >= model.idle_rpm - 1e-6


def test_batch_equals_per_vehicle_when_every_vehicle_is_accel_limited() -> None:
    rng, accel_rng = random.Random(3), random.Random(4)
    n, dt = 12, 1.0 / 240.0
    scalar = [Autopilot(MODELS["quad"], dt) for _ in range(n)]
    batch = BatchAutopilot(MODELS["quad"], n, dt)
    targets = [replace(random_target(rng, accel_rng), max_accel_xy=accel_rng.uniform(0.5, 5))
               for _ in range(n)]  # fmt: skip
    packed = TargetArrays.from_targets(targets)  # the same arrays every step, as a fleet's
    for _ in range(10):
        states = [random_state(rng) for _ in range(n)]
        rows = [ap.update(s, t) for ap, s, t in zip(scalar, states, targets, strict=True)]
        got = batch.update(state_matrix(states), packed)
        np.testing.assert_allclose(got, np.array(rows).T, rtol=1e-9, atol=1e-6)


def gentle_state(rng: random.Random) -> RigidState:
    """Near hover: small errors, tilts and rates, so that no motor saturates."""
    s = RigidState()
    s.x, s.y, s.z = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(4.8, 5.2)
    s.vx, s.vy, s.vz = (rng.uniform(-0.2, 0.2) for _ in range(3))
    s.p, s.q, s.r = (rng.uniform(-0.02, 0.02) for _ in range(3))
    q = [rng.gauss(0, 0.002) for _ in range(3)] + [1.0]
    n = math.sqrt(sum(c * c for c in q))
    s.qx, s.qy, s.qz, s.qw = (c / n for c in q)
    s.rot = _quat_to_rot(s.qx, s.qy, s.qz, s.qw)
    return s


@pytest.mark.parametrize("yaw", ["every", "none", "rate"])
def test_batch_equals_per_vehicle_near_hover(yaw: str) -> None:
    """The unsaturated mixer and the heading paths taken when every target, or none, sets a
    heading (the batch skips its per-vehicle selections there) still match the scalar."""
    model, n, dt = MODELS["quad"], 8, 1.0 / 240.0
    rng = random.Random(11)
    scalar = [Autopilot(model, dt) for _ in range(n)]
    batch = BatchAutopilot(model, n, dt)
    heading = {"every": lambda: {"yaw": rng.uniform(-0.05, 0.05)}, "none": dict,
               "rate": lambda: {"yaw_rate": rng.uniform(-0.1, 0.1)}}[yaw]  # fmt: skip
    targets = [Target(position=(0.0, 0.0, 5.0), max_speed_xy=5.0, max_accel_xy=2.5, **heading())
               for _ in range(n)]  # fmt: skip
    packed = TargetArrays.from_targets(targets)
    lo, hi = (math.sqrt(f / model.kf) for f in Mixer(model).thrust_bounds_n)
    states = [gentle_state(rng) for _ in range(n)]  # held: the feed-forward stays small
    for _ in range(10):
        expected = np.array([ap.update(s, t) for ap, s, t in zip(scalar, states, targets,
                                                                  strict=True)]).T  # fmt: skip
        got = batch.update(state_matrix(states), packed)
        assert lo < expected.min() and expected.max() < hi  # no motor saturated
        np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-6)
        np.testing.assert_allclose(batch.yaw_sp, [ap.yaw_setpoint for ap in scalar],
                                   rtol=1e-12, atol=1e-12)  # fmt: skip
