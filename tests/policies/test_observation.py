"""Observation layout and sizes, neighbour features, sanitising, the action mapping."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from policies.base import FleetObservation
from policies.guidance import guidance_velocity
from policies.observation import (
    HISTORY,
    NEIGHBOUR_FEATURES,
    OWN_FEATURES,
    ActionSpec,
    ObservationSpec,
    build_observation,
    traffic_gate,
)
from policies.orca import OrcaController


def _fleet(n: int, spread: float = 3.0) -> FleetObservation:
    rng = np.random.default_rng(n)
    pos = rng.uniform(-spread * n, spread * n, (n, 3))
    return FleetObservation(positions=pos, velocities=rng.normal(0, 1, (n, 3)),
                            targets=pos + rng.normal(0, 5, (n, 3)),
                            max_speed_mps=np.full(n, 4.0))


@pytest.mark.parametrize("n", [1, 2, 6, 20, 50])
@pytest.mark.parametrize("k", [0, 3, 6])
def test_layout_size_for_any_fleet_and_k(n: int, k: int) -> None:
    spec = ObservationSpec(neighbours=k)
    x = build_observation(_fleet(n), np.zeros((n, HISTORY, 3)), 1.5, spec)
    assert x.shape == (n, OWN_FEATURES + NEIGHBOUR_FEATURES * k) == (n, spec.size)
    assert x.dtype == np.float32 and np.all(np.isfinite(x))
    mask = x[:, OWN_FEATURES:].reshape(n, k, NEIGHBOUR_FEATURES)[:, :, -1] if k else None
    if k:
        assert np.array_equal(mask.sum(axis=1), np.full(n, min(k, n - 1)))


def test_neighbours_are_nearest_first_and_relative() -> None:
    pos = np.array([[0.0, 0, 5], [1.0, 0, 5], [0, 4.0, 5], [10.0, 0, 5]])
    vel = np.array([[0.0, 0, 0], [-1.0, 0, 0], [0, 0, 0], [0, 0, 0]])
    obs = FleetObservation(pos, vel, pos, np.full(4, 2.0))
    x = build_observation(obs, np.zeros((4, HISTORY, 3)), 1.5, ObservationSpec(neighbours=2))
    n0 = x[0, OWN_FEATURES:].reshape(2, NEIGHBOUR_FEATURES)
    scale = 4 * 1.5
    assert n0[0, :3] == pytest.approx([1 / scale, 0, 0], abs=1e-6)   # vehicle 1, nearest
    assert n0[1, :3] == pytest.approx([0, 4 / scale, 0], abs=1e-6)   # vehicle 2
    assert n0[0, 3:6] == pytest.approx([-0.5, 0, 0], abs=1e-6)       # relative velocity / vmax
    assert n0[0, 7] == pytest.approx(1.0 / 5.0, abs=1e-6)            # closest approach in 1 s
    assert n0[0, 8] == pytest.approx(0.0, abs=1e-6)                  # ... at zero distance


def test_obstacles_count_as_neighbours() -> None:
    obs = FleetObservation(np.array([[0.0, 0, 5]]), np.zeros((1, 3)), np.array([[5.0, 0, 5]]),
                           np.array([3.0]), obstacle_positions=np.array([[2.0, 0, 5]]),
                           obstacle_velocities=np.zeros((1, 3)))
    x = build_observation(obs, np.zeros((1, HISTORY, 3)), 1.5, ObservationSpec(neighbours=2))
    n0 = x[0, OWN_FEATURES:].reshape(2, NEIGHBOUR_FEATURES)
    assert n0[0, -1] == 1.0 and n0[1, -1] == 0.0 and n0[0, 0] > 0


def test_non_finite_inputs_are_sanitised() -> None:
    obs = _fleet(3)
    obs.positions[1, 0] = np.nan
    obs.velocities[2, 1] = np.inf
    x = build_observation(obs, np.zeros((3, HISTORY, 3)), 1.5, ObservationSpec())
    assert np.all(np.isfinite(x)) and np.abs(x).max() <= 10.0


def test_history_is_in_the_observation_newest_first() -> None:
    obs = _fleet(2)
    hist = np.zeros((2, HISTORY, 3))
    hist[0, 0] = [0.5, -0.5, 0.25]
    x = build_observation(obs, hist, 1.5, ObservationSpec())
    assert x[0, 11:14] == pytest.approx([0.5, -0.5, 0.25])


def test_zero_action_is_the_guidance_law_and_sum_is_clipped() -> None:
    obs = _fleet(4)
    spec = ActionSpec()
    assert np.allclose(spec.setpoints(obs, np.zeros((4, 3))), guidance_velocity(obs))
    v = spec.setpoints(obs, np.ones((4, 3)) * 5.0)  # out of range actions are clipped
    assert np.all(np.linalg.norm(v[:, :2], axis=1) <= 4.0 + 1e-9)
    assert np.all(np.abs(v[:, 2]) <= spec.max_vertical_mps + 1e-9)


def test_zero_action_on_the_orca_base_is_orca_and_the_base_is_observed() -> None:
    obs = _fleet(6, spread=0.4)  # close together: ORCA bends the guidance velocities
    orca = OrcaController.for_near_miss(1.5)
    spec = ActionSpec(base="orca")
    base = spec.base_velocity(obs, 1.5)
    assert np.allclose(base, orca.setpoints(obs))
    assert not np.allclose(base, guidance_velocity(obs))
    assert np.allclose(spec.setpoints(obs, np.zeros((6, 3)), base), base)
    assert np.allclose(spec.setpoints(obs, np.zeros((6, 3)), near_miss_m=1.5), base)
    history = np.zeros((6, HISTORY, 3))
    with_base = build_observation(obs, history, 1.5, ObservationSpec(), base)
    plain = build_observation(obs, history, 1.5, ObservationSpec())
    column = 11 + 3 * HISTORY + 7  # where the base velocity sits in the layout
    vmax = obs.max_speed_mps[:, None]
    assert np.allclose(with_base[:, column:column + 3], base / vmax, atol=1e-6)
    assert np.allclose(plain[:, column:column + 3], guidance_velocity(obs) / vmax, atol=1e-6)
    with pytest.raises(ValueError, match="unknown action base 'rvo'"):
        ActionSpec(base="rvo")


def test_shielded_action_is_orca_applied_to_base_plus_correction() -> None:
    obs = _fleet(6, spread=0.4)
    orca = OrcaController.for_near_miss(1.5)
    plain, shielded = ActionSpec(base="orca"), ActionSpec(base="orca", shield=True)
    actions = np.random.default_rng(3).uniform(-1.0, 1.0, (6, 3))
    raw = plain.setpoints(obs, actions, near_miss_m=1.5)
    out = shielded.setpoints(obs, actions, near_miss_m=1.5)
    assert np.allclose(out, orca.setpoints(obs, preferred=raw))
    assert not np.allclose(out, raw)  # this crowd forbids some of the corrections
    nano = ActionSpec(base="orca", shield=True).setpoints(obs, actions, near_miss_m=0.3)
    small = OrcaController.for_near_miss(0.3)  # the shield follows the airframe
    assert np.allclose(nano, small.setpoints(obs, preferred=ActionSpec(base="orca").setpoints(
        obs, actions, near_miss_m=0.3)))


def test_traffic_gate_leaves_a_lone_vehicle_on_its_base_and_opens_in_traffic() -> None:
    pos = np.array([[0.0, 0.0, 5.0], [4.0, 0.0, 5.0], [30.0, 0.0, 5.0], [60.0, 0.0, 5.0]])
    vel = np.zeros((4, 3))
    vel[3] = [-10.0, 0.0, 0.0]  # 30 m from vehicle 2 but 10 m/s closing: 10 m in 2 s
    obs = FleetObservation(positions=pos, velocities=vel, targets=pos + [5.0, 5.0, 0.0],
                           max_speed_mps=np.full(4, 5.0))
    gate = traffic_gate(obs, radius_m=6.0)
    assert gate[0] == 1.0 and gate[1] == 1.0  # 4 m apart, inside the radius
    assert gate[2] == pytest.approx(2.0 - 10.0 / 6.0)  # fading: closest approach 10 m
    assert gate[3] == pytest.approx(gate[2])
    alone = traffic_gate(replace(obs, velocities=np.zeros((4, 3))), radius_m=6.0)
    assert alone[2] == 0.0 and alone[3] == 0.0  # 26 and 30 m, not closing
    spec, plain = ActionSpec(gate=4.0), ActionSpec()
    actions = np.ones((4, 3))
    gated = spec.setpoints(replace(obs, velocities=np.zeros((4, 3))), actions, near_miss_m=1.5)
    base = guidance_velocity(replace(obs, velocities=np.zeros((4, 3))))
    assert np.allclose(gated[2:], base[2:])  # nobody near: exactly the base controller
    assert np.allclose(gated[:2], plain.setpoints(replace(obs, velocities=np.zeros((4, 3))),
                                                  actions, near_miss_m=1.5)[:2])
    assert np.all(traffic_gate(FleetObservation(positions=pos[:1], velocities=vel[:1],
                                                targets=pos[:1], max_speed_mps=np.ones(1)),
                               6.0) == 0.0)


def test_handback_leaves_a_conflict_about_to_happen_to_the_base_controller() -> None:
    pos = np.array([[0.0, 0.0, 5.0], [1.6, 0.0, 5.0], [20.0, 0.0, 5.0], [25.0, 0.0, 5.0]])
    obs = FleetObservation(positions=pos, velocities=np.zeros((4, 3)),
                           targets=pos + [5.0, 5.0, 0.0], max_speed_mps=np.full(4, 5.0))
    spec = ActionSpec(gate=4.0, handback=2.0)
    scale = spec.correction_scale(obs, near_miss_m=1.5)
    assert scale[0] == pytest.approx((1.6 - 1.5) / 1.5)  # 1.6 m apart: nearly handed back
    assert scale[2] == scale[3] == 1.0  # 5 m apart: in traffic, not in conflict
    closing = replace(obs, velocities=np.array([[0.0] * 3, [0.0] * 3, [2.0, 0, 0], [-2.0, 0, 0]]))
    assert spec.correction_scale(closing, 1.5)[2] == 0.0  # 5 m, but they meet within 2 s
    base = guidance_velocity(closing)
    out = spec.setpoints(closing, np.ones((4, 3)), base, near_miss_m=1.5)
    assert np.allclose(out[2:], base[2:])


def test_observation_does_not_depend_on_where_the_fleet_is() -> None:
    obs = _fleet(4)
    shifted = FleetObservation(obs.positions + [250.0, -80.0, 0.0], obs.velocities,
                               obs.targets + [250.0, -80.0, 0.0], obs.max_speed_mps)
    spec = ObservationSpec()
    a = build_observation(obs, np.zeros((4, HISTORY, 3)), 1.5, spec)
    b = build_observation(shifted, np.zeros((4, HISTORY, 3)), 1.5, spec)
    assert np.allclose(a, b, atol=1e-5)
