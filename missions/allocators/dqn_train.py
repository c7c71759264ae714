"""Training of the learned allocators: plain DQN (``drl``) and GMP-DRL (``gmp_drl``).

The paper's settings are the defaults (:class:`TrainConfig`): replay buffer
10 000, mini-batch 64, ``gamma`` 0.99, epsilon-greedy from 1.0, times 0.995
per episode, down to 0.01, target sync every 10 episodes, 2000 episodes, one
gradient step per decision.

With ``priors`` on (GMP-DRL, the paper's Algorithm 1) two things change:

1. before training, the single-objective solutions ``S_M*``, ``S_L*`` and
   ``S_T*`` of :mod:`missions.allocators.game` (matching-max, range-min,
   time-min) are rolled out through the MDP on every training instance and
   their transitions stored in the replay buffer;
2. while epsilon is above ``prior_threshold``, an exploratory step takes the
   vehicle one of the three priors (chosen at random, per step) gives the task
   instead of a uniformly random admissible vehicle; below it, every step is
   the network's greedy action.

A prior's vehicle that the mask rejects (appending in decision order can
differ from the prior's route order) is replaced by a uniformly random
admissible one. Training cycles through a pool of instances drawn at random
per episode, so one network learns several scales at once.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from missions.allocators.dqn import Learner, ReplayBuffer, greedy
from missions.allocators.game import PRIORS
from missions.allocators.insertion import construct
from missions.allocators.mdp import AllocationEnv, Observation
from missions.evaluate import Problem

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Hyper-parameters (the paper's where it gives them)."""

    episodes: int = 2000
    buffer: int = 10_000
    batch: int = 64
    gamma: float = 0.99
    eps_start: float = 1.0
    eps_decay: float = 0.995
    eps_min: float = 0.01
    target_sync: int = 10
    """Episodes between target-network synchronisations."""
    lr: float = 1e-3
    hidden: int = 64
    priors: bool = True
    """GMP-DRL (True) or plain DQN (False)."""
    prior_threshold: float = 0.1
    """Above this epsilon, exploration follows the game priors."""
    seed: int = 0

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.batch < 1 or self.buffer < self.batch:
            raise ValueError("episodes and batch must be >= 1 and buffer >= batch")
        if not 0 < self.gamma <= 1 or not 0 < self.eps_decay <= 1:
            raise ValueError("gamma and eps_decay must be in (0, 1]")


@dataclass
class Instance:
    """A training mission with its MDP and the vehicle each prior gives each task."""

    name: str
    env: AllocationEnv
    priors: list[list[int]] = field(default_factory=list)


def prior_owners(problem: Problem) -> list[list[int]]:
    """Per prior (``S_M*``, ``S_L*``, ``S_T*``) the vehicle index of each task (-1: undone)."""
    owners = []
    for name in PRIORS:
        owner = [-1] * problem.n
        for i, route in enumerate(construct(problem, name)):
            for j in route:
                owner[j] = i
        owners.append(owner)
    return owners


def make_instance(name: str, problem: Problem, priors: bool) -> Instance:
    """An instance, with its priors when GMP-DRL needs them."""
    return Instance(name, AllocationEnv(problem), prior_owners(problem) if priors else [])


@dataclass
class EpisodeLog:
    """What one training episode gave."""

    episode: int
    instance: str
    reward: float
    """Cumulative reward (``S = U + alpha + beta`` when every task is done)."""
    done_share: float
    epsilon: float
    loss: float


class Trainer:
    """DQN or GMP-DRL training on a pool of instances (see the module docstring)."""

    def __init__(self, instances: Sequence[Instance], config: TrainConfig) -> None:
        if not instances:
            raise ValueError("training needs at least one instance")
        self.instances, self.config = list(instances), config
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.learner = Learner.create(config.hidden, config.lr, config.gamma)
        width = max(inst.env.p.n_vehicles for inst in self.instances)
        self.buffer = ReplayBuffer(config.buffer, width)
        self.epsilon = config.eps_start
        self.history: list[EpisodeLog] = []
        if config.priors:
            self.seed_buffer()

    def seed_buffer(self) -> None:
        """Algorithm 1, lines 1-4: the priors' transitions go into the buffer."""
        for inst in self.instances:
            for owner in inst.priors:
                self._run(inst, self._follow(owner), learn=False, prior=True)

    def _follow(self, owner: list[int]) -> Callable[[Observation, int], int]:
        return lambda obs, j: self._prior(obs, owner[j])

    def _prior(self, obs: Observation, vehicle: int) -> int:
        if vehicle >= 0 and obs.mask[vehicle]:
            return vehicle
        return int(self.rng.choice(np.flatnonzero(obs.mask)))

    def _act(self, inst: Instance, obs: Observation, j: int) -> int:
        explore = self.rng.random() < self.epsilon
        if self.config.priors:
            if explore and self.epsilon > self.config.prior_threshold:
                k = int(self.rng.integers(len(inst.priors)))
                return self._prior(obs, inst.priors[k][j])
            return greedy(self.learner.online, obs)
        if explore:
            return int(self.rng.choice(np.flatnonzero(obs.mask)))
        return greedy(self.learner.online, obs)

    def _run(self, inst: Instance, policy: Callable[[Observation, int], int], *,
             learn: bool, prior: bool = False) -> tuple[float, float]:
        env, total, losses = inst.env, 0.0, []
        env.reset()
        obs = env.observe() if not env.done else None
        while obs is not None:
            action = policy(obs, env.current)
            reward = env.step(action)
            total += reward
            nxt = env.observe() if not env.done else None
            self.buffer.add(obs, action, reward, nxt, prior=prior)
            if learn and self.buffer.size >= self.config.batch:
                losses.append(self.learner.update(self.buffer.sample(self.rng, self.config.batch)))
            obs = nxt
        return total, float(np.mean(losses)) if losses else 0.0

    def episode(self) -> EpisodeLog:
        """One training episode on a random instance; epsilon decays after it."""
        inst = self.instances[int(self.rng.integers(len(self.instances)))]
        reward, loss = self._run(inst, lambda obs, j: self._act(inst, obs, j), learn=True)
        done = 1 - len(inst.env.undone) / inst.env.p.n
        entry = EpisodeLog(len(self.history), inst.name, reward, done, self.epsilon, loss)
        self.history.append(entry)
        self.epsilon = max(self.config.eps_min, self.epsilon * self.config.eps_decay)
        if len(self.history) % self.config.target_sync == 0:
            self.learner.sync()
        return entry

    def train(self, checkpoint: Path | None = None, every: int = 100,
              metadata: dict[str, Any] | None = None) -> list[EpisodeLog]:
        """All episodes, saving a checkpoint every ``every`` episodes and at the end."""
        while len(self.history) < self.config.episodes:
            entry = self.episode()
            if entry.episode % every == 0:
                log.info("episode %d %s reward %.4f eps %.3f", entry.episode, entry.instance,
                         entry.reward, entry.epsilon)
            if checkpoint is not None and (len(self.history) % every == 0
                                           or len(self.history) == self.config.episodes):
                save(self, checkpoint, metadata or {})
        return self.history


def compact(history: Sequence[EpisodeLog]) -> dict[str, list[Any]]:
    """The history as one rounded list per field (small enough to ship beside the weights)."""
    return {
        "instance": [e.instance for e in history],
        "reward": [round(e.reward, 5) for e in history],
        "done_share": [round(e.done_share, 4) for e in history],
        "epsilon": [round(e.epsilon, 5) for e in history],
        "loss": [float(f"{e.loss:.3g}") for e in history],
    }


def save(trainer: Trainer, path: Path, metadata: dict[str, Any]) -> None:
    """Weights to ``path`` (``.pt``), config, history and ``metadata`` beside it (``.json``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(trainer.learner.online.state_dict(), path.with_suffix(".pt"))
    meta = {**metadata, "config": asdict(trainer.config), "episodes_done": len(trainer.history),
            "history": compact(trainer.history)}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=1))
