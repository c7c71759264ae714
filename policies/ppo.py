"""The learned controller: a PPO actor network with shared weights over vehicles.

A shipped policy is two files side by side: ``NAME.pt`` (the actor's weights,
float32) and ``NAME.json`` (the observation layout it was trained on, the
observation normalisation statistics, the action scaling, and the training
command, steps, seed, wall time and evaluation figures). Loading checks the
layout against this code's; a policy for another layout is refused with a
clear error and never flown.

`PPOController` evaluates every vehicle in one batched forward pass: each
vehicle's observation (`policies.observation`) is one row, the network's
mean action is the vehicle's velocity correction, added to its base velocity
(the guidance law's, or ORCA's, as the policy's `ActionSpec.base` says). It
keeps each vehicle's last actions by vehicle id.
"""

from __future__ import annotations

import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from policies.base import FleetObservation
from policies.observation import HISTORY, ActionSpec, ObservationSpec, build_observation

TRAINED_DIR = Path(__file__).resolve().parent / "trained"
DEFAULT_POLICY = TRAINED_DIR / "ppo_swarm"
"""The policy the server flies by default (``.pt`` + ``.json``)."""
NET_ARCH = (512, 512, 256)


class PolicyFileError(ValueError):
    """A policy file is missing, damaged, or made for another observation layout."""


def actor_network(obs_size: int, net_arch: tuple[int, ...] = NET_ARCH) -> nn.Sequential:
    """The actor as stable-baselines3 builds it: ReLU MLP then a linear head to 3 actions."""
    layers: list[nn.Module] = []
    last = obs_size
    for width in net_arch:
        layers += [nn.Linear(last, width), nn.ReLU()]
        last = width
    layers.append(nn.Linear(last, 3))
    return nn.Sequential(*layers)


class ActorPolicy:
    """Normalise, forward, clip: the deterministic action of a trained policy."""

    def __init__(
        self,
        network: nn.Sequential,
        obs_spec: ObservationSpec,
        action_spec: ActionSpec,
        obs_mean: np.ndarray,
        obs_var: np.ndarray,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        self.network = network.eval()
        self.obs_spec = obs_spec
        self.action_spec = action_spec
        self.obs_mean = np.asarray(obs_mean, dtype=np.float32)
        self.obs_std = np.sqrt(np.asarray(obs_var, dtype=np.float32) + epsilon)
        self.clip_obs = clip_obs
        self.metadata = metadata or {}

    def act(self, observations: np.ndarray) -> np.ndarray:
        """(N, D) raw observations -> (N, 3) actions in [-1, 1]."""
        x = np.clip((observations - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
        with torch.no_grad():
            out = self.network(torch.as_tensor(x, dtype=torch.float32)).numpy()
        return np.clip(out, -1.0, 1.0)

    def save(self, path: Path, metadata: dict[str, Any]) -> None:
        """Write ``path.pt`` and ``path.json`` (``metadata`` merged into the layout record)."""
        path.parent.mkdir(parents=True, exist_ok=True)
        torch.save(self.network.state_dict(), path.with_suffix(".pt"))
        record = {
            **metadata,
            "observation": self.obs_spec.as_dict(),
            "action": asdict(self.action_spec),
            "net_arch": [m.out_features for m in self.network
                         if isinstance(m, nn.Linear)][:-1],
            "normalisation": {
                "mean": [float(v) for v in self.obs_mean],
                "var": [float(v) for v in (self.obs_std**2)],
                "clip_obs": self.clip_obs,
                "epsilon": 0.0,
            },
        }
        path.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")


def load_policy(path: Path | str = DEFAULT_POLICY) -> ActorPolicy:
    """Load ``path.pt`` + ``path.json``; raises `PolicyFileError` on any mismatch."""
    base = Path(path)
    if base.suffix in (".pt", ".json"):
        base = base.with_suffix("")
    meta_file, weights_file = base.with_suffix(".json"), base.with_suffix(".pt")
    for f in (meta_file, weights_file):
        if not f.is_file():
            raise PolicyFileError(f"policy file {f} not found")
    try:
        meta = json.loads(meta_file.read_text())
        obs = meta["observation"]
        spec = ObservationSpec(neighbours=int(obs["neighbours"]), version=int(obs["version"]))
    except (ValueError, KeyError, TypeError) as exc:
        raise PolicyFileError(f"{meta_file}: not a policy metadata file ({exc})") from None
    expected = ObservationSpec(neighbours=spec.neighbours)
    if spec.version != expected.version or int(obs.get("size", -1)) != expected.size:
        raise PolicyFileError(
            f"{meta_file}: policy was trained on observation layout version {spec.version} "
            f"(size {obs.get('size')}), this code builds version {expected.version} "
            f"(size {expected.size}); retrain it with `swarmlink train controller`")
    norm = meta.get("normalisation", {})
    mean, var = np.asarray(norm.get("mean", [])), np.asarray(norm.get("var", []))
    if mean.shape != (spec.size,) or var.shape != (spec.size,):
        raise PolicyFileError(f"{meta_file}: normalisation statistics do not match the "
                              f"observation size {spec.size}")
    network = actor_network(spec.size, tuple(meta.get("net_arch", NET_ARCH)))
    try:
        state = torch.load(weights_file, map_location="cpu", weights_only=True)
        network.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError, OSError) as exc:
        raise PolicyFileError(f"{weights_file}: weights do not fit the network "
                              f"({str(exc).splitlines()[0]})") from None
    try:
        action = ActionSpec(**meta.get("action", {}))
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{meta_file}: bad action scaling ({exc})") from None
    return ActorPolicy(network, spec, action, mean, var, float(norm.get("clip_obs", 10.0)),
                       float(norm.get("epsilon", 0.0)) or 1e-8, meta)


class PPOController:
    """The shipped (or a given) PPO policy behind the `Controller` interface.

    Args:
        policy: A loaded policy, or a path; default the shipped one.
        near_miss_m: The airframe's near-miss distance [m], an input of the
            policy that tells it how far apart to keep (1.5 quad, 0.3 nano).
        shield: Pass the policy's set-points through ORCA (`ActionSpec.shield`),
            so the learned correction cannot steer into a neighbour; None keeps
            what the policy file says (how it was trained).
    """

    name = "ppo"

    def __init__(self, policy: ActorPolicy | Path | str | None = None,
                 near_miss_m: float = 1.5, shield: bool | None = None,
                 name: str = "ppo") -> None:
        if policy is None or isinstance(policy, (str, Path)):
            policy = load_policy(policy or DEFAULT_POLICY)
        # One thread: a batch of tens of rows gains nothing from more, and on a busy
        # machine torch's thread pool turns a 1 ms forward pass into hundreds of ms,
        # which would stall the control tick.
        torch.set_num_threads(1)
        self.policy = policy
        self.near_miss_m = near_miss_m
        self.name = name
        self.action_spec = (policy.action_spec if shield is None
                            else replace(policy.action_spec, shield=shield))
        self._history: dict[int, np.ndarray] = {}

    def reset(self) -> None:
        self._history.clear()

    def setpoints(self, obs: FleetObservation) -> np.ndarray:
        n = len(obs)
        if n == 0:
            return np.zeros((0, 3))
        ids = obs.vehicle_ids if obs.vehicle_ids is not None else np.arange(n)
        history = np.stack([self._history.get(int(i), np.zeros((HISTORY, 3))) for i in ids])
        spec = self.action_spec
        base = spec.base_velocity(obs, self.near_miss_m)
        x = build_observation(obs, history, self.near_miss_m, self.policy.obs_spec, base)
        actions = self.policy.act(x)
        for i, vid in enumerate(ids):
            h = np.roll(history[i], 1, axis=0)
            h[0] = actions[i]
            self._history[int(vid)] = h
        return spec.setpoints(obs, actions, base, self.near_miss_m)
