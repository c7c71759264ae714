"""A short training run saves a policy that loads and flies; mismatched files are refused."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from policies import make_controller
from policies.base import FleetObservation
from policies.guidance import guidance_velocity
from policies.observation import ActionSpec, ObservationSpec
from policies.orca import OrcaController
from policies.ppo import (
    DEFAULT_POLICY,
    ActorPolicy,
    PolicyFileError,
    PPOController,
    actor_network,
    load_policy,
)
from policies.runner import run_episode
from policies.scenarios import pool_scenario
from policies.sim import SimConfig
from policies.train import TrainConfig, export_checkpoint, parse_fleets, train


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("train")
    cfg = TrainConfig(total_steps=1024, fleets="quad:2,nano:2", n_steps=128, batch_size=64,
                      n_epochs=1, checkpoint_every=256, eval_every=10**9, net_arch=[32, 32])
    meta = train(cfg, run, command="test", eval_policy=False)
    assert meta["steps"] >= 1024
    return run


def test_short_training_saves_a_policy_that_loads_and_flies(trained: Path) -> None:
    meta = json.loads((trained / "policy" / "ppo_swarm.json").read_text())
    assert meta["command"] == "test" and meta["seed"] == 0
    assert meta["observation"] == ObservationSpec().as_dict()
    assert (trained / "checkpoints" / "latest.zip").is_file()
    policy = load_policy(trained / "policy" / "ppo_swarm")
    scenario = pool_scenario(2, 3, seed=0, max_speed_mps=2.0)
    result = run_episode(PPOController(policy), scenario, SimConfig(randomise=False),
                         max_time_s=5.0)
    assert result.vehicles == 2 and np.isfinite(result.distance_m)


def test_training_resumes_from_its_checkpoint(trained: Path) -> None:
    cfg = TrainConfig(total_steps=1536, fleets="ignored:1")
    meta = train(cfg, trained, resume=True, command="test", eval_policy=False)
    assert meta["steps"] >= 1536 and meta["config"]["fleets"] == "quad:2,nano:2"


def test_fine_tuning_starts_from_another_runs_weights_under_its_own_settings(
    trained: Path, tmp_path: Path
) -> None:
    cfg = TrainConfig(total_steps=128, fleets="quad:2", n_steps=128, batch_size=64, n_epochs=1,
                      eval_every=10**9, learning_rate=1e-12, shield=True,
                      init_from=str(trained))
    meta = train(cfg, tmp_path / "tuned", command="test", eval_policy=False)
    assert 128 <= meta["steps"] < 1024  # its own step count, not the source's
    assert meta["config"]["net_arch"] == [32, 32] and meta["config"]["init_from"] == str(trained)
    tuned = load_policy(tmp_path / "tuned" / "policy" / "ppo_swarm")
    source = load_policy(trained / "policy" / "ppo_swarm")
    assert tuned.action_spec.shield and not source.action_spec.shield
    for a, b in zip(tuned.network.parameters(), source.network.parameters(), strict=True):
        assert np.allclose(a.detach().numpy(), b.detach().numpy(), atol=1e-5)
    with pytest.raises(FileNotFoundError, match="no config.json to start from"):
        train(TrainConfig(total_steps=64, init_from=str(tmp_path / "nothing")),
              tmp_path / "other", command="test", eval_policy=False)


def test_training_starts_from_a_policy_file_with_its_actor_and_statistics(
    trained: Path, tmp_path: Path
) -> None:
    source = load_policy(trained / "policy" / "ppo_swarm")
    cfg = TrainConfig(total_steps=128, fleets="quad:2", n_steps=128, batch_size=64, n_epochs=1,
                      eval_every=10**9, net_arch=[32, 32], gate=4.0,
                      init_policy=str(trained / "policy" / "ppo_swarm"),
                      critic_warmup_rollouts=1)
    meta = train(cfg, tmp_path / "tuned", command="test", eval_policy=False)
    tuned = load_policy(tmp_path / "tuned" / "policy" / "ppo_swarm")
    assert tuned.action_spec.gate == 4.0 and meta["config"]["gate"] == 4.0
    for a, b in zip(tuned.network.parameters(), source.network.parameters(), strict=True):
        assert np.allclose(a.detach().numpy(), b.detach().numpy())  # the warm-up froze it
    assert np.allclose(tuned.obs_mean, source.obs_mean, atol=1e-3)
    with pytest.raises(PolicyFileError, match="not this run's --net-arch"):
        train(replace(cfg, net_arch=[16]), tmp_path / "other", command="test",
              eval_policy=False)
    with pytest.raises(PolicyFileError, match="set --action-base guidance"):
        train(replace(cfg, action_base="orca"), tmp_path / "third", command="test",
              eval_policy=False)


def test_orca_based_training_starts_at_orca_and_ships_its_base(tmp_path: Path) -> None:
    cfg = TrainConfig(total_steps=128, fleets="quad:2", n_steps=64, batch_size=64, n_epochs=1,
                      eval_every=10**9, net_arch=[16], action_base="orca")
    meta = train(cfg, tmp_path, command="test", eval_policy=False)
    assert meta["config"]["action_base"] == "orca"
    policy = load_policy(tmp_path / "policy" / "ppo_swarm")
    assert policy.action_spec.base == "orca"
    with pytest.raises(FileNotFoundError, match="no best evaluation"):
        export_checkpoint(tmp_path, evaluate=False, best=True)
    policy.save(tmp_path / "best" / "ppo_swarm", {"steps": 64})  # as a periodic evaluation does
    exported = export_checkpoint(tmp_path, evaluate=False, best=True)
    assert exported["steps"] == 64 and exported["steps_trained"] == meta["steps"]
    assert "best periodic evaluation" in exported["selected"]
    assert load_policy(tmp_path / "policy" / "ppo_swarm").action_spec.base == "orca"
    changed = export_checkpoint(tmp_path, evaluate=False, action={"handback": 2.5})
    assert changed["action_changed_at_export"]["trained_with"]["handback"] == 0.0
    assert load_policy(tmp_path / "policy" / "ppo_swarm").action_spec.handback == 2.5
    meta_file = tmp_path / "policy" / "ppo_swarm.json"
    bad = json.loads(meta_file.read_text())
    bad["action"]["base"] = "rvo"
    meta_file.write_text(json.dumps(bad))
    with pytest.raises(PolicyFileError, match="action base 'rvo'"):
        load_policy(tmp_path / "policy" / "ppo_swarm")


def test_policy_for_another_layout_is_refused(trained: Path, tmp_path: Path) -> None:
    for suffix in (".pt", ".json"):
        shutil.copy(trained / "policy" / f"ppo_swarm{suffix}", tmp_path / f"p{suffix}")
    meta = json.loads((tmp_path / "p.json").read_text())
    meta["observation"]["version"] = 0
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError, match="layout version 0"):
        load_policy(tmp_path / "p")
    meta["observation"] = {"version": 2, "neighbours": 4, "size": 78}
    (tmp_path / "p.json").write_text(json.dumps(meta))
    with pytest.raises(PolicyFileError, match="normalisation|weights"):
        load_policy(tmp_path / "p")
    (tmp_path / "p.pt").write_bytes(b"not torch")
    with pytest.raises(PolicyFileError):
        load_policy(tmp_path / "p")
    with pytest.raises(PolicyFileError, match="not found"):
        load_policy(tmp_path / "missing")


def test_behaviour_cloning_fits_the_teacher_and_warmup_freezes_the_actor(
        tmp_path: Path) -> None:
    cfg = TrainConfig(total_steps=256, fleets="quad:4", n_steps=64, batch_size=64, n_epochs=1,
                      bc_steps=1200, bc_epochs=20, critic_warmup_rollouts=3,
                      checkpoint_every=10**9, eval_every=10**9, net_arch=[32, 32])
    meta = train(cfg, tmp_path, command="test", eval_policy=False)
    bc = meta["behaviour_cloning"]
    assert bc["samples"] >= 1200 and bc["final_mse"] < 0.5 * bc["initial_mse"]


def test_critic_warmup_leaves_the_actor_untouched(tmp_path: Path) -> None:
    import torch
    from stable_baselines3 import PPO

    from policies.train import CriticWarmup, make_vec_env

    cfg = TrainConfig(fleets="quad:2", net_arch=[16])
    model = PPO("MlpPolicy", make_vec_env(cfg), n_steps=32, batch_size=32, n_epochs=2,
                policy_kwargs={"net_arch": [16]}, device="cpu", seed=0)
    before = [p.detach().clone() for p in model.policy.action_net.parameters()]
    critic = [p.detach().clone() for p in model.policy.value_net.parameters()]
    model.learn(64, callback=CriticWarmup(1))  # one rollout of 2 x 32 steps, critic only
    assert all(torch.equal(a, b) for a, b in zip(before, model.policy.action_net.parameters(),
                                                  strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(critic,
                                                      model.policy.value_net.parameters(),
                                                      strict=True))
    model.learn(128, callback=CriticWarmup(1))  # the second rollout trains the actor too
    assert not all(torch.equal(a, b) for a, b in zip(before,
                                                      model.policy.action_net.parameters(),
                                                      strict=True))


def test_fleet_spec_errors_name_the_bad_part() -> None:
    assert parse_fleets("quad:3, nano:2") == [("quad", 3), ("nano", 2)]
    with pytest.raises(ValueError, match="'heli:2'"):
        parse_fleets("quad:1,heli:2")


def test_shipped_policy_loads_and_matches_the_layout() -> None:
    policy = load_policy()
    assert policy.obs_spec == ObservationSpec(neighbours=policy.obs_spec.neighbours)
    assert DEFAULT_POLICY.with_suffix(".pt").stat().st_size < 5_000_000
    meta = policy.metadata
    for key in ("command", "steps", "seed", "wall_time_s", "evaluation"):
        assert key in meta


def _zero_policy() -> ActorPolicy:
    """A policy whose correction is always zero: it flies its base (the guidance law)."""
    spec = ObservationSpec()
    network = actor_network(spec.size, (8,))
    for param in network.parameters():
        torch.nn.init.zeros_(param)
    return ActorPolicy(network, spec, ActionSpec(base="guidance"), np.zeros(spec.size),
                       np.ones(spec.size))


def test_the_shield_turns_a_head_on_correction_into_orca_and_names_follow() -> None:
    obs = FleetObservation(
        positions=np.array([[0.0, 0.0, 5.0], [4.0, 0.0, 5.0]]),
        velocities=np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]]),
        targets=np.array([[20.0, 0.0, 5.0], [-20.0, 0.0, 5.0]]),
        max_speed_mps=np.array([5.0, 5.0]),
        vehicle_ids=np.array([1, 2]),
    )
    bare = PPOController(_zero_policy(), shield=False).setpoints(obs)
    shielded = PPOController(_zero_policy(), shield=True).setpoints(obs)
    assert np.allclose(bare, guidance_velocity(obs))
    orca = OrcaController.for_near_miss(1.5).setpoints(obs, preferred=guidance_velocity(obs))
    assert np.allclose(shielded, orca)
    closing = lambda v: float(v[0, 0] - v[1, 0])  # noqa: E731 - speed along the line A -> B
    assert closing(shielded) < closing(bare) - 1.0
    as_trained = make_controller("ppo")
    assert as_trained.name == "ppo"
    assert as_trained.action_spec == as_trained.policy.action_spec  # the file's own setting
    shield = make_controller("ppo-shielded")
    assert shield.name == "ppo-shielded" and shield.action_spec.shield
