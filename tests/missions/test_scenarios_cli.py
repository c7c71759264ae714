"""Scenario generator, mission JSON round trip, CLI commands and a benchmark smoke run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from missions.bench import bench_command, run_allocation_benchmark
from missions.cli_commands import (
    bench_command_line,
    build_parser,
    cmd_allocate,
    cmd_allocators,
)
from missions.scenarios import SCALES, load_mission, paper_scenario, save_mission


@pytest.mark.parametrize("scale", list(SCALES))
def test_paper_scales(scale: str) -> None:
    mission = paper_scenario(scale, 0)
    n_vehicles, n_targets = SCALES[scale]
    assert len(mission.vehicles) == n_vehicles and len(mission.targets) == n_targets
    assert len(mission.task_specs()) == 3 * n_targets
    assert {v.role for v in mission.vehicles} == {"recon", "strike", "assess"}
    for v in mission.vehicles:
        assert v.position is not None and all(0 <= c <= 100 for c in v.position[:2])


def test_generator_is_seeded() -> None:
    assert paper_scenario("small", 3) == paper_scenario("small", 3)
    assert paper_scenario("small", 3) != paper_scenario("small", 4)


def test_resources_and_ranges_bind_for_some_vehicles() -> None:
    binding_resource = binding_range = 0
    for seed in range(5):
        mission = paper_scenario("medium", seed)
        for v in mission.vehicles:
            (name, carried), = v.resources.items()
            role_use = sum(t.resource_use for target in mission.targets for t in target.tasks
                           if t.kind == v.role)
            binding_resource += carried < role_use
            far = max(((v.position[0] - t.position[0]) ** 2
                       + (v.position[1] - t.position[1]) ** 2) ** 0.5 for t in mission.targets)
            binding_range += v.max_range_m < 2 * far
    assert binding_resource > 0 and binding_range > 0


def test_mission_json_round_trip(tmp_path: Path) -> None:
    mission = paper_scenario("small", 1)
    save_mission(mission, tmp_path / "m.json")
    assert load_mission(tmp_path / "m.json") == mission


def test_cli_commands(tmp_path: Path) -> None:
    assert "lns" in cmd_allocators().splitlines()
    save_mission(paper_scenario("small", 0), tmp_path / "m.json")
    plan = json.loads(cmd_allocate(tmp_path / "m.json", "hungarian"))
    assert plan["metrics"]["constraints_ok"] is True
    assert {"start_s", "end_s"} <= set(plan["routes"][0]["tasks"][0])


def test_add_subcommands_parses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    save_mission(paper_scenario("small", 0), tmp_path / "m.json")
    args = parser.parse_args(["allocate", str(tmp_path / "m.json"), "--method", "game",
                              "--seed", "2", "--time-limit", "0.5"])
    assert args.func(args) == 0
    assert json.loads(capsys.readouterr().out)["method"] == "game"
    args = parser.parse_args(["allocate", str(tmp_path / "m.json"), "--method", "nope"])
    assert args.func(args) == 2
    args = parser.parse_args(["bench", "allocation", "--seeds", "1"])
    assert args.seeds == 1 and callable(args.func)


def test_benchmark_smoke(tmp_path: Path) -> None:
    result = run_allocation_benchmark(tmp_path, seeds=1, scales=("small",),
                                      methods=["hungarian", "game", "reference"],
                                      progress=False, pool_seeds=0)
    small = result["summary"]["small"]
    assert small["reference"]["gap_ref"] == 0.0
    assert small["hungarian"]["gap_best"] >= 0.0
    assert (tmp_path / "allocation.md").read_text().count("| hungarian |") == 1
    first = (tmp_path / "allocation.md").read_text().splitlines()[0]
    assert first == (f"Produced by `swarmlink bench allocation --out {tmp_path} --seeds 1 "
                     "--scales small --methods hungarian game reference --pool-seeds 0`")
    assert (tmp_path / "range_time_small.png").stat().st_size > 0
    assert json.loads((tmp_path / "allocation.json").read_text())["runs"]


def test_bench_command_line() -> None:
    parser = build_parser()
    argv = ["bench", "allocation", "--out", "benchmarks/allocation", "--seeds", "10"]
    args = parser.parse_args(argv)
    canonical = "swarmlink bench allocation --out benchmarks/allocation --seeds 10"
    assert bench_command_line(args, ["pytest"]) == canonical
    assert bench_command_line(args, ["/usr/bin/swarmlink", *argv]) == canonical
    assert bench_command_line(args, ["/x/missions/cli_commands.py", *argv]) == (
        "python -m missions.cli_commands bench allocation --out benchmarks/allocation "
        "--seeds 10")
    long = parser.parse_args([*argv[:-1], "5", "--long-budgets"])
    assert bench_command_line(long, ["pytest"]) == (
        "swarmlink bench allocation --out benchmarks/allocation --seeds 5 --long-budgets")
    assert bench_command("out", 2, ["small"], None, 0.5, None, 3) == (
        "swarmlink bench allocation --out out --seeds 2 --scales small --time-limit 0.5")
