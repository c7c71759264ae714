"""`swarmlink bench filter`: what the safety filter costs per control tick, at 50 and 200 vehicles.

The scenes are real: a pool of 3N waypoints and an antipodal swap of N quads
are flown behind the filter in the training simulation, and every tick's
observation and controller set-points are recorded. Then, with nothing else
in the process, the filter alone is timed on the recording (``--repeats``
passes, each tick's median kept), and so is the policy plus the filter, the
whole per-tick cost of the learned controller in the server. Writes
``filter_cost.md`` and ``filter_cost.json``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from policies import CONTROLLERS

TARGET_MS = {50: 2.0, 200: 8.0}
"""The filter's budget per tick [ms] by fleet size (and 10 ms for policy plus filter at 200)."""


def record(n: int, family: str, controller: str, seed: int = 0,
           max_time_s: float = 120.0) -> list[tuple[Any, np.ndarray]]:
    """(observation, controller set-points) of every tick of one flight behind the filter."""
    from policies import make_controller
    from policies.runner import run_episode
    from policies.safety import FilteredController
    from policies.scale_study import scale_scenarios
    from policies.sim import SimConfig

    scenario = {s.name.split("-")[0]: s for s in scale_scenarios(n, "quad", seed)}[family]
    ticks: list[tuple[Any, np.ndarray]] = []
    filtered = make_controller(controller + "+filter", 1.5)
    assert isinstance(filtered, FilteredController)

    class Recorder:
        name = filtered.name

        def setpoints(self, obs: Any) -> np.ndarray:
            ref = filtered.inner.setpoints(obs)
            ticks.append((obs, ref))
            return filtered.safety.filter(obs, ref)

        def reset(self) -> None:
            filtered.reset()

    run_episode(Recorder(), scenario, SimConfig(model="quad", autopilot_hz=120.0),
                max_time_s=max_time_s, seed=seed)
    return ticks


def time_filter(ticks: list[tuple[Any, np.ndarray]], repeats: int,
                policy: Any = None) -> dict[str, float]:
    """Per-tick wall time [ms] of the filter (after ``policy``'s forward pass, if given)."""
    from policies.safety import FilterConfig, SafetyFilter

    per_tick = np.zeros((repeats, len(ticks)))
    for r in range(repeats):
        safety = SafetyFilter(FilterConfig.for_near_miss(1.5))
        if policy is not None:
            policy.reset()
        for k, (obs, ref) in enumerate(ticks):
            started = time.perf_counter()
            wanted = policy.setpoints(obs) if policy is not None else ref
            safety.filter(obs, wanted)
            per_tick[r, k] = time.perf_counter() - started
    ms = np.median(per_tick, axis=0) * 1e3
    return {"ticks": len(ticks), "p50_ms": round(float(np.median(ms)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3), "max_ms": round(float(ms.max()), 3)}


def run(out: Path, sizes: list[int], controller: str, repeats: int, command: str) -> dict[str, Any]:
    from policies import make_controller
    from policies.bench import machine_state

    rows = []
    started = time.monotonic()
    for n in sizes:
        for family in ("pool", "antipodal"):
            print(f"recording {family} of {n} ({controller}+filter) ...", file=sys.stderr)
            ticks = record(n, family, controller)
            row = {"vehicles": n, "scenario": family, "controller": controller,
                   "filter": time_filter(ticks, repeats)}
            if n == max(sizes):
                policy = make_controller("ppo", 1.5)
                row["ppo_plus_filter"] = time_filter(ticks, repeats, policy)
            rows.append(row)
            print(json.dumps(row), file=sys.stderr)
    result = {"command": command, "machine": machine_state(), "repeats": repeats,
              "wall_s": round(time.monotonic() - started, 1), "rows": rows}
    out.mkdir(parents=True, exist_ok=True)
    (out / "filter_cost.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "filter_cost.md").write_text(render(result))
    return result


def render(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [
        "# The safety filter's cost per control tick", "",
        f"Produced by `{result['command']}` in {result['wall_s']:.0f} s, on cores "
        f"{m['cpu_affinity']} (load average {m['load_avg_1_5_15']} at the start). Scenes: "
        "each flight behind the filter in the training simulation, recorded tick by tick, "
        f"then replayed {result['repeats']} times through a fresh filter (per tick the median "
        "of the passes). Budget: 2 ms at 50 vehicles, 8 ms at 200; policy plus filter 10 ms "
        "at 200.", "",
        "| vehicles | scenario | controller flown | ticks | filter p50 ms | p99 ms | max ms | "
        "ppo + filter p50 ms | p99 ms |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        f, both = r["filter"], r.get("ppo_plus_filter")
        tail = f"{both['p50_ms']:.2f} | {both['p99_ms']:.2f}" if both else "- | -"
        lines.append(f"| {r['vehicles']} | {r['scenario']} | {r['controller']} | {f['ticks']} | "
                     f"{f['p50_ms']:.2f} | {f['p99_ms']:.2f} | {f['max_ms']:.2f} | {tail} |")
    return "\n".join(lines) + "\n"


def _main(args: argparse.Namespace) -> int:
    command = "swarmlink " + shlex.join(sys.argv[sys.argv.index("bench"):]) \
        if "bench" in sys.argv else "swarmlink bench filter"
    result = run(Path(args.out), args.sizes, args.controller, args.repeats, command)
    print(render(result), end="")
    return 0


def add_bench_subcommand(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``filter`` under the program's ``bench`` group."""
    p = kinds.add_parser("filter", help="the safety filter's cost per tick at 50 and 200 "
                         "vehicles (pools and swaps)",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="benchmarks/controller")
    p.add_argument("--sizes", nargs="+", type=int, default=[50, 200])
    p.add_argument("--controller", default="guidance", choices=list(CONTROLLERS),
                   help="the controller flown behind the filter to make the scenes")
    p.add_argument("--repeats", type=int, default=3, help="replays of each recording")
    p.set_defaults(func=_main)
