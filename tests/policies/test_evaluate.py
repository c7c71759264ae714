"""`swarmlink eval controller`: protocol coverage, a tiny real evaluation, the targets table."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from policies.evaluate import (
    METRIC_HEADER,
    WAYPOINT_COUNTS,
    EvalConfig,
    policy_id,
    protocol,
    render_markdown,
    run_evaluation,
)
from policies.pool import LARGE_BOUND, SMALL_BOUND
from server.cli import main


def test_protocol_covers_the_thesis_grid_swaps_and_dense_pool() -> None:
    rows = protocol(EvalConfig(waypoints=WAYPOINT_COUNTS))
    thesis = [r for r in rows if r.family == "thesis"]
    assert len(thesis) == 2 * 5 * 2
    assert {(r.bound, r.waypoints, r.mode) for r in thesis} == {
        (b, w, m) for b in ("small", "large") for w in WAYPOINT_COUNTS
        for m in ("distance", "sequential")
    }  # fmt: skip
    for r in thesis:
        sc = r.build(3)
        assert r.airframe == "nano" and sc.n_vehicles == 6 and len(sc.waypoints) == r.waypoints
        assert sc.mode == r.mode
        assert sc.bounds == (SMALL_BOUND if r.bound == "small" else LARGE_BOUND)
    swaps = {r.name: r.build(0) for r in rows if r.family == "swap"}
    assert {k: s.n_vehicles for k, s in swaps.items()} == {"swap-6": 6, "swap-12": 12,
                                                           "swap-20": 20, "swap-50": 50}
    (dense,) = [r for r in rows if r.family == "dense"]
    sc = dense.build(0)
    assert (sc.n_vehicles, len(sc.waypoints), sc.bounds) == (6, 60, SMALL_BOUND)
    assert dense.airframe == "quad"


def test_subsets_by_family_name_and_waypoints() -> None:
    names = [r.name for r in protocol(EvalConfig(scenarios=("thesis",), waypoints=(60,)))]
    assert names == ["small-60-distance", "small-60-sequential", "large-60-distance",
                     "large-60-sequential"]  # fmt: skip
    picked = protocol(EvalConfig(scenarios=("large-500-sequential", "swap-12"), waypoints=(20,)))
    assert [r.name for r in picked] == ["large-500-sequential", "swap-12"]


def test_bad_requests_are_refused_by_name(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown scenario 'swap-7'"):
        protocol(EvalConfig(scenarios=("swap-7",)))
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        run_evaluation(tmp_path, EvalConfig(controllers=("pid",)), progress=False)


def test_tiny_evaluation_writes_table_json_and_plots(tmp_path: Path) -> None:
    cfg = EvalConfig(scenarios=("small-20-distance",), controllers=("guidance", "orca"), seeds=1,
                     plot_scenario="small-20-distance")  # fmt: skip
    run_evaluation(tmp_path, cfg, progress=False, command="eval-test")
    data = json.loads((tmp_path / "controller_eval.json").read_text())
    assert data["commands"] == ["eval-test"]
    assert [r["controller"] for r in data["runs"]] == ["guidance", "orca"]
    for run in data["runs"]:
        assert run["completion"] == run["completed"] / run["waypoints"] and run["waypoints"] == 20
        assert run["distance_m"] > 0 and run["mission_time_s"] > 0
        assert run["min_separation_m"] > 0 and run["near_misses"] >= 0 and run["collisions"] >= 0
    summary = {s["controller"]: s for s in data["summary"]}
    assert summary["orca"]["thesis_distance_m"] == 76.63
    assert summary["guidance"]["distance_m"] == pytest.approx(data["runs"][0]["distance_m"])
    assert set(data["trajectories"]["by_controller"]) == {"guidance", "orca"}
    table = (tmp_path / "controller_eval.md").read_text()
    header = next(line for line in table.splitlines() if line.startswith("| bound"))
    for column in ("thesis distance m", "thesis time s", *METRIC_HEADER):
        assert f"| {column} |" in header
    assert "| small | 20 | distance | guidance | 76.63 | 22.89 | 1 | " in table
    assert "| small | 20 | distance | orca |" in table
    for png in ("trajectories.png", "pool_scaling.png"):
        assert (tmp_path / png).stat().st_size > 10_000


def _summary(name: str, controller: str, near: float, time_s: float) -> dict[str, object]:
    return {
        "name": name, "family": "swap", "airframe": "quad", "bound": "", "waypoints": 6,
        "mode": "distance", "controller": controller, "runs": 2, "completion": 1.0,
        "failed": 0.0, "distance_m": 100.0, "mission_time_s": time_s, "min_separation_m": 1.9,
        "near_misses": near, "collisions": 0.0, "unfinished": 0,
        "thesis_distance_m": None, "thesis_time_s": None,
    }  # fmt: skip


def test_targets_table_compares_ppo_with_guidance_and_orca() -> None:
    result = {
        "commands": [], "config": {"seeds": 2, "near_miss_m": {"quad": 1.5, "nano": 0.3}},
        "machine": {"load_avg_1_5_15": [0.1, 0.1, 0.1]},
        "summary": [_summary("swap-6", "guidance", 20.0, 10.0),
                    _summary("swap-6", "orca", 1.0, 12.0),
                    _summary("swap-6", "ppo", 1.0, 10.5)],
    }  # fmt: skip
    table = render_markdown(result)
    row = next(line for line in table.splitlines() if line.startswith("| swap-6 | ppo | 100.0"))
    assert row == "| swap-6 | ppo | 100.0 | 95 | 1.0 | 1.0 | 0 | 5 | -12 |"
    assert "| swap-6 | quad | ppo | 2 | 100.0 |" in table


def test_cli_runs_a_subset_and_reports_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(
        [
            "eval",
            "controller",
            "--scenarios",
            "swap-6",
            "--controllers",
            "guidance",
            "--seeds",
            "1",
            "--max-time",
            "2",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    assert code == 0
    assert "| swap-6 | quad | guidance |" in capsys.readouterr().out
    assert main(["eval", "controller", "--scenarios", "nowhere", "--out", str(tmp_path)]) == 2
    assert "unknown scenario 'nowhere'" in capsys.readouterr().err


def test_keep_adds_flights_to_an_earlier_evaluation(tmp_path: Path) -> None:
    base = EvalConfig(scenarios=("swap-6",), controllers=("guidance",), seeds=1, max_time_s=2.0)
    first = run_evaluation(tmp_path, base, progress=False, command="first")
    again = replace(base, controllers=("guidance", "orca"), seeds=2)
    merged = run_evaluation(tmp_path, again, progress=False, command="second", keep=True)
    assert merged["runs"][0] == first["runs"][0]
    assert sorted((r["controller"], r["seed"]) for r in merged["runs"]) == [
        ("guidance", 0),
        ("guidance", 1),
        ("orca", 0),
        ("orca", 1),
    ]
    assert merged["commands"] == ["first", "second"]
    assert {s["controller"]: s["runs"] for s in merged["summary"]} == {"guidance": 2, "orca": 2}
    with pytest.raises(ValueError, match="max_time_s=2.0"):
        run_evaluation(tmp_path, replace(base, max_time_s=3.0), progress=False, keep=True)


def _policy(path: Path, seed: int) -> Path:
    """A PPO policy of the shipped shape with random weights, saved at ``path``."""
    import numpy as np
    import torch

    from policies.observation import ActionSpec, ObservationSpec
    from policies.ppo import ActorPolicy, actor_network

    torch.manual_seed(seed)
    spec = ObservationSpec()
    ActorPolicy(actor_network(spec.size), spec, ActionSpec(), np.zeros(spec.size),
                np.ones(spec.size)).save(path, {"steps": 0})  # fmt: skip
    return path


def test_keep_flies_ppo_again_when_the_policy_changed(tmp_path: Path) -> None:
    first, second = _policy(tmp_path / "a" / "p", 0), _policy(tmp_path / "b" / "p", 1)
    out = tmp_path / "out"
    cfg = EvalConfig(scenarios=("swap-6",), controllers=("guidance", "ppo"), seeds=1,
                     max_time_s=1.0, policy=str(first))  # fmt: skip
    old = run_evaluation(out, cfg, progress=False)
    new = run_evaluation(out, replace(cfg, policy=str(second)), progress=False, keep=True)
    ids = {r["controller"]: r.get("policy_id") for r in new["runs"]}
    assert len(new["runs"]) == 2 and ids["guidance"] is None
    assert ids["ppo"] == policy_id(second) != policy_id(first)
    assert new["runs"][0] == old["runs"][0]
