"""The Gymnasium environment and its per-vehicle vectorisation, on the SITL physics."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from policies.env import EnvConfig, SwarmEnv, VehicleVecEnv
from policies.scenarios import antipodal_scenario, pool_scenario
from policies.sim import SimConfig, SwarmSim


def test_env_passes_gymnasium_checks() -> None:
    env = SwarmEnv(EnvConfig(n_vehicles=3), seed=0)
    check_env(env, skip_render_check=True)
    env.close()


def test_reset_reposes_bodies_and_same_seed_same_episode() -> None:
    env = SwarmEnv(EnvConfig(n_vehicles=6), seed=3)
    body = env.sim.world.body_id(0)
    obs_a, _ = env.reset(seed=5)
    first = [env.step(np.zeros((6, 3)))[0] for _ in range(5)]
    obs_b, _ = env.reset(seed=5)
    second = [env.step(np.zeros((6, 3)))[0] for _ in range(5)]
    assert env.sim.world.body_id(0) == body  # the world was not rebuilt
    assert np.array_equal(obs_a, obs_b)
    assert all(np.array_equal(a, b) for a, b in zip(first, second, strict=True))
    env.close()


def test_pool_episode_completes_and_reports_per_vehicle_info() -> None:
    env = SwarmEnv(EnvConfig(n_vehicles=2, sim=SimConfig(randomise=False)), seed=0)
    scenario = pool_scenario(2, 4, seed=1, max_speed_mps=3.0)
    env.reset(seed=0, options={"scenario": scenario})
    total = np.zeros(2)
    for _ in range(400):
        _, _, term, trunc, info = env.step(np.zeros((2, 3)))
        total += info["rewards"]
        if term or trunc:
            break
    assert term and not trunc
    assert info["completed"].sum() == 4 and info["failed"].sum() == 0
    assert info["position"].shape == (2, 3) and info["available"] == 0
    assert np.all(total > 0)


def test_collision_ends_the_episode_with_the_penalty() -> None:
    env = SwarmEnv(EnvConfig(n_vehicles=2, sim=SimConfig(randomise=False)), seed=0)
    env.reset(seed=0, options={"scenario": antipodal_scenario(2, radius_m=4.0)})
    for _ in range(200):
        _, _, term, _, info = env.step(np.zeros((2, 3)))
        if term:
            break
    assert info["collided"] and term
    assert np.all(info["rewards"] <= -10.0 + 12.0)


def test_vehicle_vec_env_slots_and_auto_reset() -> None:
    envs = [SwarmEnv(EnvConfig(n_vehicles=n, episode_len_sec=1.0), seed=n) for n in (1, 3)]
    venv = VehicleVecEnv(envs)
    assert venv.num_envs == 4
    obs = venv.reset()
    assert obs.shape == (4, envs[0].observation_space.shape[1])
    for _ in range(10):
        obs, rew, done, infos = venv.step(np.zeros((4, 3)))
    assert rew.shape == (4,) and done.shape == (4,)
    assert np.all(done)  # 1 s episodes: every fleet ended at the 10th tick
    assert all("terminal_observation" in i for i in infos)
    assert infos[0]["TimeLimit.truncated"] is True
    venv.close()


def test_safety_log_counts_near_miss_entries_not_ticks() -> None:
    sim = SwarmSim(2, SimConfig(randomise=False))
    sim.reset(np.array([[0.0, 0.0, 5.0], [1.0, 0.0, 5.0]]))
    for _ in range(10):
        sim.step(np.zeros((2, 3)))
    assert sim.safety.near_misses == 1 and sim.safety.min_separation_m == pytest.approx(1.0,
                                                                                         abs=0.05)
    assert sim.safety.collisions == 0
    sim.close()


def test_vehicles_flown_into_each_other_count_a_collision() -> None:
    """Contacts are only queried when two centres are within reach; a real crash still counts."""
    sim = SwarmSim(2, SimConfig(randomise=False))
    sim.reset(np.array([[0.0, 0.0, 5.0], [2.0, 0.0, 5.0]]))
    for _ in range(20):
        sim.step(np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]]))
    assert sim.safety.collisions >= 1
    assert sim.safety.min_separation_m < sim._contact_reach_m
    sim.close()


def test_velocity_setpoints_are_slewed_at_wpnav_accel_as_the_sitl_flies_guided() -> None:
    """A step to 5 m/s takes about 5 / WPNAV_ACCEL seconds, as in the SITL's GUIDED mode."""
    def speed_after(ticks: int, **limits: float) -> float:
        sim = SwarmSim(1, SimConfig(randomise=False, **limits))
        sim.reset(np.array([[0.0, 0.0, 5.0]]))
        for _ in range(ticks):
            sim.step(np.array([[5.0, 0.0, 0.0]]))
        speed = float(np.linalg.norm(sim.velocities()[0, :2]))
        sim.close()
        return speed

    accel = SwarmSim(1, SimConfig()).model.limits.decel_xy_mps2  # the default WPNAV_ACCEL
    limited = speed_after(5)  # 0.5 s
    assert limited == pytest.approx(0.5 * accel, abs=0.5)
    assert speed_after(5, wpnav_accel_mps2=1.0) == pytest.approx(0.5, abs=0.3)
    assert speed_after(5, wpnav_accel_mps2=float("inf")) > limited + 0.5
    assert speed_after(30, wpnav_speed_mps=2.0) == pytest.approx(2.0, abs=0.2)
