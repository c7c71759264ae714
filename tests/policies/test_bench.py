"""`swarmlink bench controller`: a tiny run writes consistent JSON and a table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from policies.bench import (
    BenchConfig,
    bench_inference,
    fleet_observation,
    make_controller,
    run_controller_benchmark,
)
from server.cli import build_parser, main

TINY = BenchConfig(sizes=(2,), inference_sizes=(3, 5), controllers=("guidance", "orca"),
                   blocks=2, block_steps=4, resets=3, inference_calls=6)  # fmt: skip


def test_tiny_benchmark_writes_json_and_table(tmp_path: Path) -> None:
    result = run_controller_benchmark(tmp_path, TINY, progress=False, command="bench-test")
    data = json.loads((tmp_path / "controller.json").read_text())
    assert data["command"] == "bench-test"
    (fleet,) = data["fleets"]
    assert fleet["n_vehicles"] == 2
    assert len(fleet["env_block_rates"]) == TINY.blocks == len(fleet["physics_block_rates"])
    for key in ("env_steps_per_s", "physics_steps_per_s", "reset_ms_median", "reset_ms_p95"):
        assert fleet[key] > 0
    assert fleet["reset_ms_p95"] >= fleet["reset_ms_median"]
    # simulated seconds per wall second follow from the step rates and the two step lengths
    assert fleet["env_sim_s_per_wall_s"] == pytest.approx(fleet["env_steps_per_s"] / 10.0)
    assert fleet["physics_sim_s_per_wall_s"] == pytest.approx(fleet["physics_steps_per_s"] / 240)
    assert fleet["env_over_physics"] == pytest.approx(
        fleet["env_sim_s_per_wall_s"] / fleet["physics_sim_s_per_wall_s"]
    )
    pairs = {(i["controller"], i["n_vehicles"]) for i in data["inference"]}
    assert pairs == {(c, n) for c in ("guidance", "orca") for n in (3, 5)}
    assert data["machine_before"]["cpu_affinity"]
    table = (tmp_path / "controller.md").read_text()
    assert "| 2 |" in table and "env / physics" in table and "| orca |" in table
    assert result["fleets"][0] == fleet


def test_ppo_inference_is_timed_shipped_or_not() -> None:
    """With no trained policy in the checkout, a network of the shipped shape is timed."""
    cfg = BenchConfig(inference_calls=6)
    figures = bench_inference("ppo", 4, cfg)
    assert figures.ms_median > 0 and figures.note


def test_unknown_controller_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        make_controller("pid", "quad")


def test_orca_controller_is_set_up_for_the_airframe() -> None:
    assert make_controller("orca", "nano").radius_m < make_controller("orca", "quad").radius_m
    ctrl = make_controller("guidance", "quad")
    assert ctrl.name == "guidance"
    assert np.isfinite(ctrl.setpoints(fleet_observation(3, np.random.default_rng(0)))).all()


def test_cli_registers_bench_controller(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(["bench", "controller", "--out", str(tmp_path)])
    assert args.sizes == [6, 20] and args.inference_sizes == [6, 20, 50]
    assert args.controllers == ["guidance", "orca", "ppo", "ppo-shielded"]
    code = main(["bench", "controller", "--out", str(tmp_path), "--sizes", "2", "--blocks", "1",
                 "--block-steps", "2", "--resets", "2", "--inference-sizes", "2",
                 "--controllers", "guidance", "--no-progress"])  # fmt: skip
    assert code == 0
    assert "Controller benchmark" in capsys.readouterr().out
    assert (tmp_path / "controller.json").is_file()
    with pytest.raises(SystemExit):
        build_parser().parse_args(["bench", "controller", "--sizes", "0"])
