"""`swarmlink bench sitl --short`: the whole benchmark runs and reports what it measured."""

from __future__ import annotations

import json
from pathlib import Path

from sitl.bench import BenchConfig, run_benchmark
from sitl.physics import World
from sitl.vehicle_models import QUAD_1500


def test_snapshot_restore_replays_the_same_steps() -> None:
    world = World()
    try:
        i = world.add_vehicle(QUAD_1500, (0.0, 0.0, 0.0))
        world.reset_vehicle(i, (0.0, 0.0, 5.0), motor_rpm=QUAD_1500.hover_rpm)
        world.set_motor_speeds(i, [QUAD_1500.hover_rpm * 1.1] * 2 + [QUAD_1500.hover_rpm] * 2)
        snap = world.snapshot()
        for _ in range(60):
            world.step()
        first = (world.state(i).position, world.motor_speeds(i))
        world.restore(snap)
        assert world.state(i).z < first[0][2] or world.state(i).position != first[0]
        for _ in range(60):
            world.step()
        assert (world.state(i).position, world.motor_speeds(i)) == first
    finally:
        world.close()


def test_short_benchmark_reports_every_part(tmp_path: Path) -> None:
    cfg = BenchConfig.short()
    lines: list[str] = []
    result = run_benchmark(cfg, tmp_path, "swarmlink bench sitl --short", report=lines.append)
    saved = json.loads((tmp_path / "sitl_bench.json").read_text())
    assert saved["sizes"] == result["sizes"]
    assert [s["vehicles"] for s in saved["sizes"]] == cfg.sizes
    for size in saved["sizes"]:
        assert size["flying"] == size["vehicles"]  # every vehicle took off and stayed up
        assert size["rtf"] > 0 and size["bare_steps_per_s"] > 0 and 0 < size["ratio"]
        costs = size["us_per_step"]
        assert set(costs) == {"state_machine", "autopilot", "physics", "telemetry", "inbound"}
        assert costs["physics"] > 0 and costs["telemetry"] > 0 and costs["autopilot"] > 0
    assert [p["processes"] for p in saved["processes"]] == [1, 2]
    assert all(p["flying"] == cfg.process_vehicles and p["rtf"] > 0 for p in saved["processes"])
    assert len(saved["processes"][1]["rtf_per_process"]) == 2
    assert len(saved["processes"][1]["cpu_rtf_per_process"]) == 2
    assert all(p["cpu_rtf"] > 0 for p in saved["processes"])
    md = (tmp_path / "sitl_bench.md").read_text()
    assert "| vehicles | flying | RTF (CPU) | RTF (wall) |" in md
    assert "--processes 2 / --processes 1" in md
    assert len(saved["meta"]["load_before"]) == 3
