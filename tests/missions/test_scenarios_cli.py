"""Scenario generator, mission JSON round trip, CLI commands and a benchmark smoke run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from missions.bench import bench_command, run_allocation_benchmark, summarise
from missions.bench_report import summary_table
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
    hungarian = small["hungarian"]  # short of the best plan, or behind it on S
    assert hungarian["gap_best_short"] == 1 if "gap_best" not in hungarian else (
        hungarian["gap_best"] >= 0.0)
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


def _row(method: str, done: int, utility: float, **info: object) -> dict[str, object]:
    return {"method": method, "tasks_done": done, "utility": utility, "info": info}


def test_gaps_put_completion_first() -> None:
    from missions.bench import add_gaps

    rows = [_row("reference", 9, 0.10, max_done=9, max_done_proven=False),
            _row("many", 10, 0.05), _row("few_but_good", 8, 0.30), _row("same", 9, 0.08)]
    add_gaps(rows)
    by = {r["method"]: r for r in rows}
    assert by["few_but_good"]["gap_best_vs"] == "short" and "gap_best" not in by["few_but_good"]
    assert by["few_but_good"]["short"] == 2
    assert by["many"]["gap_best"] == 0.0 and by["many"]["gap_ref_vs"] == "ahead"
    assert by["same"]["gap_ref"] > 0 and by["same"]["gap_best_vs"] == "short"
    assert not any("gap_bound" in r for r in rows)  # the maximum is not proven
    proven = [_row("reference", 9, 0.10, max_done=9, max_done_proven=True, utility_bound=0.2),
              _row("same", 9, 0.08), _row("few", 8, 0.3)]
    add_gaps(proven)
    assert proven[1]["gap_bound"] > proven[1]["gap_ref"] > 0
    assert proven[2]["gap_bound_vs"] == "short"
    summary = summarise([{**r, "scale": "s", "seed": 0, "wall_time_s": 0.0,
                          "constraints_ok": True, **{k: 0.0 for k in (
                              "matching_degree", "total_distance_m", "makespan_s",
                              "total_time_s", "completion_rate")}} for r in rows])
    assert summary["s"]["few_but_good"]["gap_best_short"] == 1
    assert "(1 short)" in summary_table(summary)


def test_benchmark_refuses_a_hint_from_a_scored_method(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="also scores"):
        run_allocation_benchmark(tmp_path, seeds=1, scales=("small",),
                                 methods=["lns", "reference"], reference_hint="auto",
                                 progress=False, pool_seeds=0)
    assert build_parser().parse_args(
        ["bench", "allocation", "--methods", "game", "reference", "--reference-hint",
         "game"]).func is not None
    args = build_parser().parse_args(["bench", "allocation", "--out", str(tmp_path),
                                      "--methods", "game", "reference",
                                      "--reference-hint", "game"])
    assert args.func(args) == 2


def test_benchmark_measures_memory_in_fresh_processes(tmp_path: Path) -> None:
    result = run_allocation_benchmark(tmp_path, seeds=1, scales=("small",),
                                      methods=["sequential", "reference"], memory=True,
                                      reference_time_s=2, reference_hint="hungarian",
                                      progress=False, pool_seeds=0)
    for row in result["runs"]:
        assert row["memory_mb"] >= 0 and row["peak_rss_mb"] > row["memory_mb"]
        assert row["call_s"] >= row["wall_time_s"]
    ref = next(r for r in result["runs"] if r["method"] == "reference")
    assert ref["info"]["hint"] == "hungarian"
    text = (tmp_path / "allocation.md").read_text()
    assert "memory [MB]" in text and "--reference-hint hungarian --memory" in text
