"""Merge per-controller `swarmlink eval controller` reports (same settings) into one.

Usage: ``python benchmarks/controller/merge_reports.py OUT PART [PART ...]``. Used
because the controllers were flown in parallel processes, one output each.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from policies import EVAL_CONTROLLERS
from policies.evaluate import (
    EvalConfig,
    machine_state,
    plot,
    protocol,
    render_markdown,
    summary_rows,
)


def merge(out: Path, parts_dirs: list[str]) -> int:
    parts = [json.loads((Path(p) / "controller_eval.json").read_text()) for p in parts_dirs]
    runs = [r for p in parts for r in p["runs"]]
    cfg_d = {k: tuple(v) if isinstance(v, list) else v for k, v in parts[0]["config"].items()}
    ran = [c for c in EVAL_CONTROLLERS if any(r["controller"] == c for r in runs)]
    cfg = EvalConfig(**{**cfg_d, "controllers": tuple(ran)})
    names = tuple(dict.fromkeys(r["name"] for r in runs))
    every = protocol(replace(cfg, scenarios=names))
    tracks: dict[str, object] = {}
    for p in parts:
        tracks.update(p["trajectories"]["by_controller"])
    merged_by = ("merged by python benchmarks/controller/merge_reports.py "
                 f"{out} {' '.join(parts_dirs)}")
    result = {
        "commands": [c for p in parts for c in p["commands"]] + [merged_by],
        "config": parts[0]["config"],
        "machine": machine_state(),
        "thesis_distance_mode": parts[0]["thesis_distance_mode"],
        "summary": summary_rows(every, ran, runs),
        "runs": runs,
        "trajectories": {"scenario": parts[0]["trajectories"]["scenario"], "seed": 0,
                         "by_controller": tracks},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "controller_eval.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "controller_eval.md").write_text(render_markdown(result))
    plot(result, out)
    return len(runs)


if __name__ == "__main__":
    print("merged", merge(Path(sys.argv[1]), sys.argv[2:]), "runs")
