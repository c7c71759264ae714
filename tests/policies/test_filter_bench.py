"""`swarmlink bench filter` on small fleets: real recorded scenes, a table and JSON."""

from __future__ import annotations

import json
from pathlib import Path

from policies.filter_bench import run


def test_the_filter_benchmark_times_real_scenes(tmp_path: Path) -> None:
    result = run(tmp_path, [6], "guidance", 1, "test")
    rows = result["rows"]
    assert [(r["vehicles"], r["scenario"]) for r in rows] == [(6, "pool"), (6, "antipodal")]
    for r in rows:
        f = r["filter"]
        assert f["ticks"] > 20 and 0.0 < f["p50_ms"] <= f["p99_ms"] <= f["max_ms"]
        assert r["ppo_plus_filter"]["p50_ms"] > 0.0
    saved = json.loads((tmp_path / "filter_cost.json").read_text())
    assert saved["rows"] == rows
    assert "| 6 | antipodal | guidance |" in (tmp_path / "filter_cost.md").read_text()
