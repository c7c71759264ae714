"""The paper's convergence study: ``drl`` and ``gmp_drl`` trained on one instance per seed.

For each seed ``s`` both methods train (training seed ``s``) on
``paper_scenario(scale, s)``, as the paper trains on its large scenario.
Reported per method over the seeds: the cumulative reward per episode (mean
and min-max band, plotted), the episodes to converge and the final reward.

Two convergence criteria, both on the moving mean of the cumulative reward
over ``WINDOW`` episodes:

* settled (:func:`converged_at`): the first episode from which the moving mean
  stays within ``TOLERANCE`` of the final reward (the mean of the last
  ``FINAL`` episodes) until the end of training;
* reached (:func:`reached_at`): the first episode at which the moving mean
  comes within ``TOLERANCE`` of the final reward.

Seeds can run in separate processes (``first_seed``) and be merged
(:func:`merge`).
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
    """First episode (1-based count) from which the moving mean stays near the final reward.

    ``len(rewards) + 1`` when even the last window is outside the band (not settled).
    """
    r = np.asarray(rewards, dtype=float)
    if len(r) < window:
        return len(r)
    target = float(np.mean(r[-final:]))
    moving = np.convolve(r, np.ones(window) / window, mode="valid")
    outside = np.flatnonzero(np.abs(moving - target) > tolerance)
    first = 0 if outside.size == 0 else int(outside[-1]) + 1
    return first + window


def reached_at(rewards: Sequence[float], window: int = WINDOW, final: int = FINAL,
               tolerance: float = TOLERANCE) -> int:
    """First episode (1-based count) at which the moving mean comes near the final reward."""
    r = np.asarray(rewards, dtype=float)
    if len(r) < window:
        return len(r)
    target = float(np.mean(r[-final:]))
    moving = np.convolve(r, np.ones(window) / window, mode="valid")
    return int(np.flatnonzero(moving >= target - tolerance)[0]) + window


def merge(out_dir: Path, sources: Sequence[Path], command: str) -> dict[str, Any]:
    """Merge the runs of several ``convergence.json`` files (seeds run apart) into ``out_dir``."""
    runs: list[dict[str, Any]] = []
    scale, episodes, commands = "", 0, []
    for source in sources:
        data = json.loads(source.read_text())
        scale, episodes = data["scale"], data["episodes"]
        runs += data["runs"]
        commands.append(data.get("command", f"(unrecorded, {source})"))
    runs.sort(key=lambda r: (r["seed"], list(METHODS).index(r["method"])))
    joined = "`, `".join(dict.fromkeys(commands))
    return _write(out_dir, runs, scale, episodes, f"{joined}`, merged by `{command}")


def run_convergence(out_dir: Path, seeds: int = 5, episodes: int = 2000, scale: str = "large",
                    command: str = "", progress: bool = True, first_seed: int = 0
                    ) -> dict[str, Any]:
    """Train both methods on every seed; write ``convergence.{json,md,png}``."""
    torch.set_num_threads(1)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs: list[dict[str, Any]] = []
    for seed in range(first_seed, first_seed + seeds):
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
        conv = [float(converged_at(r["rewards"])) for r in group]
        reach = [float(reached_at(r["rewards"])) for r in group]
        final = [statistics.fmean(r["rewards"][-FINAL:]) for r in group]
        done = [statistics.fmean(r["done_share"][-FINAL:]) for r in group]
        sd = statistics.stdev if len(group) > 1 else (lambda _: 0.0)
        out[method] = {"runs": len(group), "unsettled": sum(
                           c > len(r["rewards"]) for c, r in zip(conv, group, strict=True)),
                       "converged_at": statistics.fmean(conv),
                       "converged_at_sd": sd(conv), "reached_at": statistics.fmean(reach),
                       "reached_at_sd": sd(reach), "final_reward": statistics.fmean(final),
                       "final_reward_sd": sd(final), "final_completion": statistics.fmean(done),
                       "first_50_reward": statistics.fmean(
                           statistics.fmean(r["rewards"][:50]) for r in group)}
    return out


def _write(out_dir: Path, runs: list[dict[str, Any]], scale: str, episodes: int,
           command: str) -> dict[str, Any]:
    summary = _summary(runs)
    result = {"scale": scale, "episodes": episodes, "command": command,
              "config": asdict(TrainConfig()),
              "criterion": {"window": WINDOW, "final": FINAL, "tolerance": TOLERANCE},
              "summary": summary, "runs": runs}
    (out_dir / "convergence.json").write_text(json.dumps(result))
    lines = [f"Produced by `{command}`\n" if command else "",
             f"Convergence on `{scale}` ({episodes} episodes per run; seeds "
             f"{sorted({r['seed'] for r in runs})}). On the {WINDOW}-episode moving mean of the "
             f"cumulative reward: *settled* = first episode from which it stays within "
             f"{TOLERANCE} of the final reward (mean of the last {FINAL} episodes; a run that "
             f"never settles counts as {episodes} + 1); *reached* = first episode at which it "
             f"comes within {TOLERANCE} of it.\n",
             "| method | runs | episodes to settle | runs not settled | episodes to reach "
             "| final reward | final completion | mean reward, first 50 episodes |",
             "|---|---|---|---|---|---|---|---|"]
    for method, s in summary.items():
        lines.append(f"| {method} | {s['runs']:.0f} | {s['converged_at']:.0f} ± "
                     f"{s['converged_at_sd']:.0f} | {s['unsettled']} | {s['reached_at']:.0f} ± "
                     f"{s['reached_at_sd']:.0f} | {s['final_reward']:.4f} ± "
                     f"{s['final_reward_sd']:.4f} | {s['final_completion']:.3f} "
                     f"| {s['first_50_reward']:.4f} |")
    lines.append("\nPer run (method, seed, settled, reached, final reward): " + "; ".join(
        f"{r['method']} {r['seed']} {converged_at(r['rewards'])} {reached_at(r['rewards'])} "
        f"{statistics.fmean(r['rewards'][-FINAL:]):.4f}" for r in runs))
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
