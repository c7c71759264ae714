"""The safety filter: minimally invasive, braking-aware, and keeping its guarantee in flight."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from policies import make_controller
from policies.base import FleetObservation
from policies.guidance import GuidanceController
from policies.runner import run_episode
from policies.safety import FilterConfig, FilteredController, SafetyFilter
from policies.scenarios import Scenario, antipodal_scenario
from policies.sim import SimConfig


def _obs(positions: list[tuple[float, float, float]], velocities: list[tuple[float, float, float]],
         speed: float = 4.0, **kwargs: np.ndarray) -> FleetObservation:
    pos = np.array(positions, dtype=float)
    return FleetObservation(positions=pos, velocities=np.array(velocities, dtype=float),
                            targets=pos, max_speed_mps=np.full(len(pos), speed), **kwargs)


def _quad_filter(**kwargs: float) -> SafetyFilter:
    return SafetyFilter(FilterConfig.for_airframe("quad", accel_mps2=3.0, **kwargs))


def test_far_apart_set_points_pass_unchanged() -> None:
    obs = _obs([(0, 0, 10), (60, 0, 10), (0, 60, 10)], [(4, 0, 0), (-4, 0, 0), (0, 0, 0)])
    u = np.array([[4.0, 0, 0], [-4.0, 0, 0], [0, 0, 0.5]])
    out = _quad_filter().filter(obs, u)
    assert np.array_equal(out, u)


def test_a_head_on_pair_is_slowed_to_its_braking_curve_and_steered_aside() -> None:
    obs = _obs([(0, 0, 10), (8, 0, 10)], [(4, 0, 0), (-4, 0, 0)])
    u = np.array([[4.0, 0, 0], [-4.0, 0, 0]])
    f = _quad_filter()
    out = f.filter(obs, u)
    cfg = f.config
    closing = out[0, 0] - out[1, 0]  # along the line joining them
    room = 8.0 - cfg.keep_out_m - 8.0 * (cfg.latency_s + cfg.tick_s)
    allowed = np.sqrt(2 * cfg.braking_share * 6.0 * room)
    assert closing <= allowed + 1e-3
    assert closing < 8.0  # it had to act
    # The tie-break sends each to its own right: opposite sideways components.
    assert out[0, 1] < -0.1 and out[1, 1] > 0.1
    assert f.stats.solves == 1 and f.stats.changed == 2


def test_a_pair_stacked_vertically_may_cross_unchanged() -> None:
    obs = _obs([(-6, 0, 10), (6, 0, 16)], [(3, 0, 0), (-3, 0, 0)])
    u = np.array([[3.0, 0, 0], [-3.0, 0, 0]])
    out = _quad_filter().filter(obs, u)
    assert np.array_equal(out, u)


def test_an_uncontrolled_vehicle_is_avoided_by_the_controlled_one_alone() -> None:
    obs = _obs([(0, 0, 10)], [(3, 0, 0)], obstacle_positions=np.array([[5.0, 0, 10]]),
               obstacle_velocities=np.zeros((1, 3)))
    out = _quad_filter().filter(obs, np.array([[3.0, 0, 0]]))
    assert out[0, 0] < 3.0


def test_the_vehicles_own_acceleration_limit_changes_the_braking() -> None:
    obs_kw = {"max_accel_mps2": np.array([1.0, 1.0])}
    pos, vel = [(0, 0, 10), (14, 0, 10)], [(4, 0, 0), (-4, 0, 0)]
    u = np.array([[4.0, 0, 0], [-4.0, 0, 0]])
    gentle = _quad_filter(tie_break=0.0).filter(_obs(pos, vel, **obs_kw), u)
    brisk = _quad_filter(tie_break=0.0).filter(_obs(pos, vel), u)
    assert gentle[0, 0] - gentle[1, 0] < brisk[0, 0] - brisk[1, 0]


def test_old_telemetry_makes_the_filter_act_sooner() -> None:
    pos, vel = [(0, 0, 10), (12, 0, 10)], [(4, 0, 0), (-4, 0, 0)]
    u = np.array([[4.0, 0, 0], [-4.0, 0, 0]])
    fresh = _quad_filter(tie_break=0.0).filter(_obs(pos, vel), u)
    stale = _quad_filter(tie_break=0.0).filter(
        _obs(pos, vel, telemetry_age_s=np.array([0.6, 0.6])), u)
    assert stale[0, 0] - stale[1, 0] < fresh[0, 0] - fresh[1, 0] - 0.1


def test_bad_settings_are_named() -> None:
    with pytest.raises(ValueError, match="accel_mps2"):
        FilterConfig(accel_mps2=0.0)
    with pytest.raises(ValueError, match="margin_m"):
        FilterConfig(margin_m=-1.0)
    with pytest.raises(ValueError, match="airframe"):
        FilterConfig.for_airframe("blimp")


def test_nan_set_points_are_treated_as_stop() -> None:
    obs = _obs([(0, 0, 10), (50, 0, 10)], [(0, 0, 0), (0, 0, 0)])
    out = _quad_filter().filter(obs, np.array([[np.nan, 0, 0], [0, np.inf, 0]]))
    assert np.all(np.isfinite(out))


def _dense_scene(seed: int, n: int) -> Scenario:
    """``n`` quads in a 16 m box, each sent to a random point of it (crossings everywhere)."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n) * 4.0
    grid = np.array([(x, y) for x in range(8) for y in range(8)], dtype=float)[:n]
    starts = np.column_stack([grid * 4.0 - side / 2, np.full(n, 10.0)])
    goals = np.column_stack([rng.uniform(-side / 2, side / 2, (n, 2)),
                             rng.uniform(9.0, 11.0, n)])
    bounds = ((-side, -side, 8.0), (side, side, 12.0))
    return Scenario(f"dense-{n}", starts, goals, bounds, "distance",
                    [[i] for i in range(n)], 4.0)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(8, 16))
def test_guarantee_holds_on_random_dense_scenes(seed: int, n: int) -> None:
    """Guidance alone collides here; behind the filter no pair comes within the separation,
    with the simulation's latency, noise, wind and mass randomised."""
    sim = SimConfig(model="quad", randomise=True, wpnav_accel_mps2=3.0)
    ctrl = FilteredController(GuidanceController(),
                              SafetyFilter(FilterConfig.for_airframe("quad", accel_mps2=3.0)))
    result = run_episode(ctrl, _dense_scene(seed, n), sim, max_time_s=25.0, seed=seed)
    assert result.collisions == 0
    assert result.near_misses == 0
    assert result.min_separation_m >= FilterConfig.for_airframe("quad").separation_m


def test_a_symmetric_swap_does_not_deadlock() -> None:
    """Eight vehicles on a ring, each to the opposite point: every path meets at the centre."""
    sim = SimConfig(model="quad", randomise=False, wpnav_accel_mps2=3.0)
    scene = antipodal_scenario(8, 10.0, spacing_m=3.0, max_speed_mps=4.0)
    ctrl = FilteredController(GuidanceController(),
                              SafetyFilter(FilterConfig.for_airframe("quad", accel_mps2=3.0)))
    result = run_episode(ctrl, scene, sim, max_time_s=60.0)
    assert result.finished and result.near_misses == 0
    assert ctrl.safety.stats.solves > 0


def test_filtered_controller_keeps_the_inner_name_and_resets_both() -> None:
    ctrl = FilteredController(make_controller("orca"), _quad_filter())
    assert ctrl.name == "orca+filter"
    ctrl.safety.stats.ticks = 5
    ctrl.reset()
    assert ctrl.safety.stats.ticks == 0


def test_training_steps_fly_behind_the_filter_when_asked() -> None:
    """An environment with ``safety_filter`` passes the policy's set-points through it: full
    actions toward a crossing stay apart, and the filter is seen to act."""
    from policies.env import EnvConfig, SwarmEnv

    env = SwarmEnv(EnvConfig(n_vehicles=6, sim=SimConfig(model="quad"), safety_filter=True),
                   seed=3)
    scene = antipodal_scenario(6, 8.0, spacing_m=3.0, max_speed_mps=5.0)
    env.reset(options={"scenario": scene})
    for _ in range(60):
        env.step(np.zeros((6, 3)))
    assert env.safety is not None and env.safety.stats.solves > 0
    assert env.sim.safety.near_misses == 0 and env.sim.safety.collisions == 0
    env.close()


def test_the_density_curriculum_starts_sparse() -> None:
    from policies.env import LAYOUTS, draw_layout

    def spread(density: float) -> float:
        rng = np.random.default_rng(4)
        scene = draw_layout(12, "quad", LAYOUTS["quad"], rng, 1.5, density)
        return float(np.ptp(scene.starts[:, 0]) + np.ptp(scene.starts[:, 1]))

    assert spread(0.25) > 1.5 * spread(1.0)
