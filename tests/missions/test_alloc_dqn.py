"""DQN / GMP-DRL training: priors in the buffer, prior-driven exploration, determinism."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pytest
import torch

from missions.allocators.dqn import Learner, QNetwork, greedy
from missions.allocators.dqn_train import TrainConfig, Trainer, make_instance
from missions.evaluate import Problem
from missions.scenarios import paper_scenario

FAST = TrainConfig(episodes=3, batch=16, buffer=2000, seed=3)


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """Training runs on one core, as it does for real; the setting is restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _instances(priors: bool, seeds: tuple[int, ...] = (0, 1)) -> list:
    return [make_instance(f"small-{s}", Problem(paper_scenario("small", s)), priors)
            for s in seeds]


def test_priors_fill_the_buffer_before_the_first_update(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[int, int]] = []
    original = Learner.update

    def spy(self: Learner, batch: tuple[torch.Tensor, ...]) -> float:
        seen.append((trainer.buffer.size, int(trainer.buffer.prior[:trainer.buffer.size].sum())))
        return original(self, batch)

    monkeypatch.setattr(Learner, "update", spy)
    instances = _instances(priors=True)
    trainer = Trainer(instances, FAST)
    stored = trainer.buffer.size
    assert all(len(inst.priors) == 3 for inst in instances)
    assert stored >= 3 * len(instances) and trainer.buffer.prior[:stored].all()
    assert not seen
    trainer.episode()
    assert seen and seen[0][1] == stored
    plain = Trainer(_instances(priors=False), replace(FAST, priors=False))
    assert plain.buffer.size == 0


def test_exploration_follows_the_priors_above_the_threshold() -> None:
    instances = _instances(priors=True, seeds=(0,))
    trainer = Trainer(instances, replace(FAST, eps_start=1.0, eps_decay=1.0))
    inst = instances[0]
    env = inst.env
    env.reset()
    followed = 0
    while not env.done:
        obs, j = env.observe(), env.current
        action = trainer._act(inst, obs, j)
        proposals = {owner[j] for owner in inst.priors if owner[j] >= 0 and obs.mask[owner[j]]}
        if proposals:
            assert action in proposals
            followed += 1
        env.step(action)
    assert followed > 0


def test_below_the_threshold_every_step_is_greedy() -> None:
    instances = _instances(priors=True, seeds=(0,))
    trainer = Trainer(instances, replace(FAST, eps_start=0.05, prior_threshold=0.1))
    inst, env = instances[0], instances[0].env
    env.reset()
    while not env.done:
        obs = env.observe()
        action = trainer._act(inst, obs, env.current)
        assert action == greedy(trainer.learner.online, obs)
        env.step(action)


@pytest.mark.parametrize("priors", [True, False])
def test_training_is_deterministic_for_a_seed(priors: bool) -> None:
    runs = []
    for _ in range(2):
        trainer = Trainer(_instances(priors), replace(FAST, priors=priors))
        history = trainer.train()
        weights = [p.detach().clone() for p in trainer.learner.online.parameters()]
        runs.append(([(e.instance, e.reward, e.loss) for e in history], weights))
    assert runs[0][0] == runs[1][0]
    assert all(torch.equal(a, b) for a, b in zip(runs[0][1], runs[1][1], strict=True))
    other = Trainer(_instances(priors), replace(FAST, priors=priors, seed=4)).train()
    assert [(e.instance, e.reward, e.loss) for e in other] != runs[0][0]


def test_one_network_scores_any_fleet_size() -> None:
    net = QNetwork(hidden=8)
    for n in (3, 10, 25):
        features = torch.zeros((2, n, net.n_features))
        mask = torch.ones((2, n), dtype=torch.bool)
        mask[:, 0] = False
        q = net(features, mask)
        assert q.shape == (2, n) and torch.isinf(q[:, 0]).all() and torch.isfinite(q[:, 1:]).all()


def test_bad_config_is_refused() -> None:
    with pytest.raises(ValueError, match="buffer"):
        TrainConfig(batch=64, buffer=10)
    with pytest.raises(ValueError, match="gamma"):
        TrainConfig(gamma=1.5)
    assert np.isclose(TrainConfig().eps_decay, 0.995)
