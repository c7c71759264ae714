"""The fleet-size study writes one row per airframe, size, scenario and controller."""

from __future__ import annotations

import json
from pathlib import Path

from policies.scale_study import run_scale_study, scale_scenarios


def test_scenarios_grow_with_the_fleet() -> None:
    small, large = scale_scenarios(2, "quad", 0), scale_scenarios(12, "quad", 0)
    assert [s.n_vehicles for s in large] == [12, 12] and len(large[0].waypoints) == 36
    assert large[0].bounds[1][0] > small[0].bounds[1][0]
    assert len(scale_scenarios(1, "nano", 0)) == 1  # no swap for a single vehicle


def test_study_writes_table_and_json(tmp_path: Path) -> None:
    result = run_scale_study(tmp_path, ["guidance"], [2], 1, ["nano"], "test")
    assert [(s["family"], s["controller"]) for s in result["summary"]] == [
        ("pool", "guidance"), ("antipodal", "guidance")]
    assert all(s["completion"] == 1.0 for s in result["summary"])
    assert json.loads((tmp_path / "scale.json").read_text())["command"] == "test"
    assert (tmp_path / "scale.md").read_text().count("| nano | 2 |") == 2
