"""The convergence study's criteria and its tiny end-to-end run and merge."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from missions.convergence import converged_at, merge, reached_at, run_convergence


def test_criteria_on_a_step_curve() -> None:
    curve = [0.0] * 300 + [1.0] * 700
    assert 300 <= converged_at(curve, window=50, final=200, tolerance=0.02) <= 350
    assert abs(converged_at(curve) - reached_at(curve)) <= 1
    noisy = list(np.r_[np.linspace(0, 1, 400), np.ones(600)])
    noisy[900] = -5.0  # a late dip moves the settling point, not the first reach
    assert reached_at(noisy) < 450 < converged_at(noisy)


def test_tiny_study_writes_and_merges(tmp_path: Path) -> None:
    threads = torch.get_num_threads()
    try:
        a = run_convergence(tmp_path / "a", seeds=1, episodes=2, scale="small", command="one")
        b = run_convergence(tmp_path / "b", seeds=1, episodes=2, scale="small", command="two",
                            first_seed=1)
    finally:
        torch.set_num_threads(threads)
    assert [r["seed"] for r in a["runs"]] == [0, 0] and [r["seed"] for r in b["runs"]] == [1, 1]
    merged = merge(tmp_path, [tmp_path / "a" / "convergence.json",
                              tmp_path / "b" / "convergence.json"], "merge")
    assert [(r["seed"], r["method"]) for r in merged["runs"]] == [
        (0, "drl"), (0, "gmp_drl"), (1, "drl"), (1, "gmp_drl")]
    assert merged["summary"]["gmp_drl"]["runs"] == 2
    report = (tmp_path / "convergence.md").read_text()
    assert "`one`, `two`, merged by `merge`" in report and "| gmp_drl | 2 |" in report
    assert json.loads((tmp_path / "convergence.json").read_text())["episodes"] == 2
    assert (tmp_path / "convergence.png").stat().st_size > 0
