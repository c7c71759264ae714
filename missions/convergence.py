"""The paper's convergence study: ``drl`` and ``gmp_drl`` trained on one instance per seed.

For each seed ``s`` both methods train (training seed ``s``) on
``paper_scenario(scale, s)``, as the paper trains on its large scenario.
Reported per method over the seeds: the cumulative reward per episode (mean
and min-max band, plotted), the episodes to converge and the final reward.

Convergence criterion (:func:`converged_at`): the first episode from which the
moving mean of the cumulative reward over ``WINDOW`` episodes stays within
``TOLERANCE`` of the final reward (the mean of the last ``FINAL`` episodes)
until the end of training.
"""

from __future__ import annotations

import json
import logging
import statistics
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from missions.allocators.dqn_train import TrainConfig, Trainer, make_instance
from missions.evaluate import Problem
from missions.scenarios import paper_scenario

log = logging.getLogger(__name__)

WINDOW, FINAL, TOLERANCE = 50, 200, 0.02
"""Moving-mean window [episodes], final-reward window [episodes], band [reward]."""
METHODS = {"drl": False, "gmp_drl": True}


def converged_at(rewards: Sequence[float], window: int = WINDOW, final: int = FINAL,
                 tolerance: float = TOLERANCE) -> int:
    """First episode (1-based count) from which the moving mean stays near the final reward."""
    r = np.asarray(rewards, dtype=float)
    if len(r) < window:
        return len(r)
    target = float(np.mean(r[-final:]))
    moving = np.convolve(r, np.ones(window) / window, mode="valid")
    outside = np.flatnonzero(np.abs(moving - target) > tolerance)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return first + window


def run_convergence(out_dir: Path, seeds: int = 5, episodes: int = 2000, scale: str = "large",
                    command: str = "", progress: bool = True) -> dict[str, Any]:
    """Train both methods on every seed; write ``convergence.{json,md,png}``."""
    torch.set_num_threads(1)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    for seed in range(seeds):
        problem = Problem(paper_scenario(scale, seed))
        for method, priors in METHODS.items():
            started = time.perf_counter()
            config = replace(TrainConfig(), episodes=episodes, seed=seed, priors=priors)
            trainer = Trainer([make_instance(f"{scale}-{seed}", problem, priors)], config)
            rewards = [e.reward for e in trainer.train()]
            runs.append({"method": method, "seed": seed, "rewards": rewards,
                         "done_share": [e.done_share for e in trainer.history],
                         "converged_at": converged_at(rewards),
                         "final_reward": statistics.fmean(rewards[-FINAL:]),
                         "seconds": time.perf_counter() - started})
            if progress:
                log.info("%s seed %d: converged at %d, final %.4f", method, seed,
                         runs[-1]["converged_at"], runs[-1]["final_reward"])
            _write(out_dir, runs, scale, episodes, command)
    return _write(out_dir, runs, scale, episodes, command)


def _summary(runs: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    out = {}
    for method in METHODS:
        group = [r for r in runs if r["method"] == method]
        if not group:
            continue
        conv = [float(r["converged_at"]) for r in group]
        final = [r["final_reward"] for r in group]
        done = [statistics.fmean(r["done_share"][-FINAL:]) for r in group]
        sd = statistics.stdev if len(group) > 1 else (lambda _: 0.0)
        out[method] = {"runs": len(group), "converged_at": statistics.fmean(conv),
                       "converged_at_sd": sd(conv), "final_reward": statistics.fmean(final),
                       "final_reward_sd": sd(final), "final_completion": statistics.fmean(done)}
    return out


def _write(out_dir: Path, runs: list[dict[str, Any]], scale: str, episodes: int,
           command: str) -> dict[str, Any]:
    summary = _summary(runs)
    result = {"scale": scale, "episodes": episodes, "config": asdict(TrainConfig()),
              "criterion": {"window": WINDOW, "final": FINAL, "tolerance": TOLERANCE},
              "summary": summary, "runs": runs}
    (out_dir / "convergence.json").write_text(json.dumps(result))
    lines = [f"Produced by `{command}`\n" if command else "",
             f"Convergence on `{scale}` ({episodes} episodes per run). Converged = first "
             f"episode from which the {WINDOW}-episode moving mean of the cumulative reward "
             f"stays within {TOLERANCE} of the final reward (mean of the last {FINAL} "
             "episodes).\n",
             "| method | runs | episodes to converge | final reward | final completion |",
             "|---|---|---|---|---|"]
    for method, s in summary.items():
        lines.append(f"| {method} | {s['runs']:.0f} | {s['converged_at']:.0f} ± "
                     f"{s['converged_at_sd']:.0f} | {s['final_reward']:.4f} ± "
                     f"{s['final_reward_sd']:.4f} | {s['final_completion']:.3f} |")
    lines.append("\nPer run (method, seed, episodes to converge, final reward): " + "; ".join(
        f"{r['method']} {r['seed']} {r['converged_at']} {r['final_reward']:.4f}" for r in runs))
    (out_dir / "convergence.md").write_text("\n".join(lines) + "\n")
    _plot(out_dir / "convergence.png", runs, scale)
    return result


def _plot(path: Path, runs: list[dict[str, Any]], scale: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for method in METHODS:
        group = [r["rewards"] for r in runs if r["method"] == method]
        if not group:
            continue
        n = min(len(g) for g in group)
        curves = np.array([np.convolve(g[:n], np.ones(10) / 10, mode="valid") for g in group])
        x = np.arange(curves.shape[1]) + 10
        ax.plot(x, curves.mean(axis=0), label=f"{method} (mean of {len(group)})")
        ax.fill_between(x, curves.min(axis=0), curves.max(axis=0), alpha=0.25)
    ax.set_xlabel("episode")
    ax.set_ylabel("cumulative reward (10-episode mean)")
    ax.set_title(f"DQN vs GMP-DRL on {scale}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
