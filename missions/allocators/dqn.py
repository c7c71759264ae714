"""The DQN of the learned allocators: a shared-weights Q-network and its replay buffer.

The paper's network maps a fixed-size state to one Q-value per vehicle, so it
serves one fleet size only. Here one small MLP scores each (task, vehicle)
pair from that vehicle's row of :meth:`missions.allocators.mdp.AllocationEnv.observe`
(the task's features, the vehicle's own and a mean/max summary of the
feasible fleet); the action space is simply the vehicles present, and the
same weights serve 3 vehicles or 25. Masked actions get ``-inf``.

The loss is the paper's: ``(R + gamma max_a' Q(s', a'; theta^-) - Q(s, a; theta))^2``
with a target network ``theta^-`` synchronised every few episodes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from torch import nn

from missions.allocators.budget import Deadline
from missions.allocators.insertion import append_rest
from missions.allocators.mdp import N_FEATURES, AllocationEnv, Observation
from missions.evaluate import Problem, Routes


class QNetwork(nn.Module):
    """Per-vehicle Q-values from per-vehicle feature rows (shared weights)."""

    def __init__(self, hidden: int = 64, n_features: int = N_FEATURES) -> None:
        super().__init__()
        self.n_features, self.hidden = n_features, hidden
        self.body = nn.Sequential(
            nn.Linear(n_features, hidden), nn.ReLU(),
            nn.Linear(hidden, hidden), nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(batch, vehicles, features), (batch, vehicles) bool -> masked Q (batch, vehicles)."""
        q = self.body(features).squeeze(-1)
        return q.masked_fill(~mask, -torch.inf)


def q_values(net: QNetwork, obs: Observation) -> np.ndarray:
    """(vehicles,) Q-values of one observation (masked vehicles as the network masks them)."""
    with torch.no_grad():
        q = net(torch.from_numpy(obs.features)[None], torch.from_numpy(obs.mask)[None])
    return q[0].numpy()


def greedy(net: QNetwork, obs: Observation) -> int:
    """The admissible vehicle with the highest Q-value."""
    return int(np.argmax(q_values(net, obs)))


@lru_cache(maxsize=8)
def load_network(path: Path) -> QNetwork:
    """The network saved at ``path`` (``.pt``, its ``.json`` metadata beside it)."""
    meta_path = path.with_suffix(".json")
    if not path.with_suffix(".pt").exists() or not meta_path.exists():
        raise FileNotFoundError(f"no trained allocator at {path.with_suffix('.pt')} "
                                f"(train one with `swarmlink train allocator`)")
    meta = json.loads(meta_path.read_text())
    net = QNetwork(hidden=int(meta["config"]["hidden"]))
    net.load_state_dict(torch.load(path.with_suffix(".pt"), weights_only=True))
    net.eval()
    return net


def rollout(net: QNetwork, problem: Problem,
            deadline: Deadline | None = None) -> tuple[Routes, dict[int, str]]:
    """The network's greedy plan, and the tasks it left undone with their reasons.

    One torch thread: the forward passes are tiny, and more threads on a busy
    machine made each one take milliseconds. When ``deadline`` runs out
    part-way (each decision times a few candidate slots per vehicle, seconds
    in all on a 600-task mission), the undecided tasks are appended cheaply in
    chain order (:func:`missions.allocators.insertion.append_rest`).
    """
    env = AllocationEnv(problem)
    with inference_mode():
        while not env.done:
            if deadline is not None and deadline.timed_out():
                append_rest(problem, env.routes, env.order[env.cursor:], "utility")
                break
            env.step(greedy(net, env.observe()))
    return env.routes, env.undone


@contextmanager
def inference_mode() -> Iterator[None]:
    """No gradients and one torch thread while a plan is decoded (the previous count after).

    The forward passes are tiny; more threads on a busy machine made each one take
    milliseconds.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            yield
    finally:
        torch.set_num_threads(threads)


class ReplayBuffer:
    """A ring buffer of ``(s, a, r, s', done)``, rows padded to ``max_vehicles``."""

    def __init__(self, capacity: int, max_vehicles: int, n_features: int = N_FEATURES) -> None:
        self.capacity, self.size, self.next = capacity, 0, 0
        shape = (capacity, max_vehicles, n_features)
        self.s, self.s2 = np.zeros(shape, np.float32), np.zeros(shape, np.float32)
        self.m = np.zeros(shape[:2], bool)
        self.m2 = np.zeros(shape[:2], bool)
        self.a = np.zeros(capacity, np.int64)
        self.r = np.zeros(capacity, np.float32)
        self.d = np.zeros(capacity, np.float32)
        self.prior = np.zeros(capacity, bool)
        """Whether the transition was stored from a game prior (Algorithm 1, line 4)."""

    def add(self, s: Observation, a: int, r: float, s2: Observation | None,
            prior: bool = False) -> None:
        """Store one transition (``s2`` None: the episode ended)."""
        k, v = self.next, s.features.shape[0]
        self.s[k], self.m[k], self.s2[k], self.m2[k] = 0, False, 0, False
        self.s[k, :v], self.m[k, :v] = s.features, s.mask
        if s2 is not None:
            self.s2[k, :v], self.m2[k, :v] = s2.features, s2.mask
        self.a[k], self.r[k], self.d[k], self.prior[k] = a, r, float(s2 is None), prior
        self.next = (k + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, rng: np.random.Generator, batch: int) -> tuple[torch.Tensor, ...]:
        """A uniform mini-batch as tensors (s, mask, a, r, s', mask', done)."""
        idx = rng.integers(0, self.size, size=batch)
        return tuple(torch.from_numpy(x[idx]) for x in
                     (self.s, self.m, self.a, self.r, self.s2, self.m2, self.d))


@dataclass
class Learner:
    """Online and target networks with their optimiser."""

    online: QNetwork
    target: QNetwork
    optimiser: torch.optim.Optimizer
    gamma: float

    @classmethod
    def create(cls, hidden: int, lr: float, gamma: float) -> Learner:
        online = QNetwork(hidden)
        target = QNetwork(hidden)
        target.load_state_dict(online.state_dict())
        return cls(online, target, torch.optim.Adam(online.parameters(), lr=lr), gamma)

    def update(self, batch: tuple[torch.Tensor, ...]) -> float:
        """One gradient step on the paper's squared TD error; returns the loss."""
        s, m, a, r, s2, m2, d = batch
        q = self.online(s, m).gather(1, a[:, None]).squeeze(1)
        with torch.no_grad():
            best = self.target(s2, m2).max(dim=1).values
            best = torch.where(torch.isfinite(best), best, torch.zeros_like(best))
            y = r + self.gamma * (1.0 - d) * best
        loss = torch.mean((y - q) ** 2)
        self.optimiser.zero_grad()
        loss.backward()
        self.optimiser.step()
        return float(loss.detach())

    def sync(self) -> None:
        """Copy the online weights into the target network."""
        self.target.load_state_dict(self.online.state_dict())
