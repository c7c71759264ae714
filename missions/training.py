"""``swarmlink train allocator``: train the weights that ``drl`` / ``gmp_drl`` ship with.

Training instances are paper scenarios (:func:`missions.scenarios.paper_scenario`)
of every requested scale with seeds from ``first_seed`` on, kept apart from the
benchmark's seeds (0..9), so the benchmark scores the network on missions it
never saw. The metadata file written beside the weights holds the command,
the configuration, the per-episode history and the figures: the final
training reward and the greedy plan's completion and score on held-out
instances (benchmark seeds ``0..holdout-1`` of each scale).
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from missions.allocators.dqn import QNetwork, rollout
from missions.allocators.dqn_train import Instance, TrainConfig, Trainer, make_instance, save
from missions.evaluate import Problem
from missions.scenarios import paper_scenario

log = logging.getLogger(__name__)

METHODS = {"gmp_drl": True, "drl": False}
"""Method name -> whether its training uses the game priors."""
FIRST_SEED = 1000
"""First scenario seed of the training instances (benchmark seeds are 0..9)."""


def training_instances(scales: Sequence[str], per_scale: int, first_seed: int,
                       priors: bool) -> list[Instance]:
    """``per_scale`` paper scenarios of each scale."""
    return [make_instance(f"{scale}-{seed}", Problem(paper_scenario(scale, seed)), priors)
            for scale in scales for seed in range(first_seed, first_seed + per_scale)]


def evaluate_network(net: QNetwork, scales: Sequence[str], seeds: Sequence[int]
                     ) -> dict[str, dict[str, float]]:
    """Per scale the greedy plan's mean completion share and score ``S`` over ``seeds``."""
    out = {}
    for scale in scales:
        done, score = [], []
        for seed in seeds:
            problem = Problem(paper_scenario(scale, seed))
            routes, _ = rollout(net, problem)
            e = problem.evaluate(routes)
            assert e is not None
            done.append(e.n_done / problem.n)
            score.append(problem.score(e))
        out[scale] = {"completion": statistics.fmean(done), "score": statistics.fmean(score)}
    return out


def train_allocator(
    method: str, out_dir: Path, config: TrainConfig, scales: Sequence[str],
    per_scale: int, first_seed: int = FIRST_SEED, holdout: int = 5, command: str = "",
) -> dict[str, Any]:
    """Train ``method``'s network, write ``<out_dir>/<method>.pt`` and ``.json``."""
    if method not in METHODS:
        raise ValueError(f"unknown learned allocator {method!r}; known: {', '.join(METHODS)}")
    if METHODS[method] != config.priors:
        raise ValueError(f"{method} trains with priors={METHODS[method]}")
    torch.set_num_threads(1)
    started = time.perf_counter()
    instances = training_instances(scales, per_scale, first_seed, config.priors)
    meta: dict[str, Any] = {
        "method": method, "command": command, "scales": list(scales),
        "instance_seeds": [first_seed, first_seed + per_scale - 1],
    }
    trainer = Trainer(instances, config)
    path = out_dir / f"{method}.pt"
    trainer.train(checkpoint=path, metadata=meta)
    last = trainer.history[-100:]
    meta["figures"] = {
        "train_seconds": round(time.perf_counter() - started, 1),
        "final_reward_last100": statistics.fmean(e.reward for e in last),
        "final_completion_last100": statistics.fmean(e.done_share for e in last),
        "holdout_seeds": [0, holdout - 1],
        "holdout": evaluate_network(trainer.learner.online, scales, range(holdout)),
    }
    save(trainer, path, meta)
    log.info("trained %s: %s", method, meta["figures"])
    return {**meta, "config": asdict(config)}
