"""Swarm size: the controllers at 2 to 200 vehicles, both airframes, with and without the filter.

For every fleet size N and airframe, a waypoint pool of 3N waypoints in a
volume whose area grows with N (so density stays comparable) and, for N > 1,
an antipodal swap of N vehicles; each flown with every controller, alone and
behind the safety filter (``NAME+filter``), over a few seeds (fewer from 100
vehicles on: ``--large-seeds``). Rows behind the filter carry its cost per
control tick (median and 99th percentile, one core). Writes ``scale.md`` and
``scale.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from tqdm import tqdm

from policies import EVAL_CONTROLLER_HELP, EVAL_CONTROLLERS, make_controller

if TYPE_CHECKING:
    from policies.scenarios import Scenario

SIZES = (2, 6, 12, 20, 50, 100, 200)
LARGE_FLEET = 100
"""From this size on a row flies ``large_seeds`` seeds (a 200-vehicle flight takes minutes)."""
SPEED_MPS = {"quad": 4.0, "nano": 2.0}
SPACING_M = {"quad": 3.0, "nano": 0.8}


def scale_scenarios(n: int, airframe: str, seed: int) -> list[Scenario]:
    """The pool and (for N > 1) the swap of one fleet size and airframe."""
    from policies.pool import SMALL_BOUND  # the simulation loads only when a study runs
    from policies.scenarios import antipodal_scenario, pool_scenario, scaled_bounds

    stretch = (3.0 if airframe == "quad" else 1.0) * math.sqrt(n / 6.0)
    speed, spacing = SPEED_MPS[airframe], SPACING_M[airframe]
    out = [pool_scenario(n, 3 * n, scaled_bounds(SMALL_BOUND, max(stretch, 0.8)), seed=seed,
                         max_speed_mps=speed, spacing_m=spacing)]
    if n > 1:
        radius = max(10.0 if airframe == "quad" else 2.5, n * spacing / (2 * math.pi))
        out.append(antipodal_scenario(n, radius, spacing_m=spacing, max_speed_mps=speed,
                                      seed=seed))
    return out


def run_scale_study(out: Path, controllers: list[str], sizes: list[int], seeds: int,
                    airframes: list[str], command: str,
                    large_seeds: int | None = None) -> dict[str, Any]:
    """Fly the study and write its table and JSON to ``out``."""
    from policies.runner import run_episode
    from policies.sim import SimConfig

    rows = []
    few = seeds if large_seeds is None else large_seeds
    jobs = [(a, n, s) for a in airframes for n in sizes
            for s in range(few if n >= LARGE_FLEET else seeds)]
    started = time.monotonic()
    for airframe, n, seed in tqdm(jobs, desc="scale study", file=sys.stderr, unit="fleet"):
        sim = SimConfig(model=airframe, autopilot_hz=240.0)
        for scenario in scale_scenarios(n, airframe, seed):
            for name in controllers:
                ctrl = make_controller(name, sim.near_miss_distance_m)
                safety = getattr(ctrl, "safety", None)
                if safety is not None:
                    safety.keep_times = True
                r = run_episode(ctrl, scenario, sim, max_time_s=240.0, seed=seed)
                cost = safety.stats.as_dict() if safety is not None else {}
                rows.append({"airframe": airframe, "vehicles": n, "seed": seed,
                             "family": scenario.name.split("-")[0], **r.as_dict(),
                             "filter_p50_ms": cost.get("p50_ms"),
                             "filter_p99_ms": cost.get("p99_ms")})
    summary = []
    for airframe in airframes:
        for n in sizes:
            for family in ("pool", "antipodal"):
                for name in controllers:
                    sel = [r for r in rows if r["airframe"] == airframe and r["vehicles"] == n
                           and r["family"] == family and r["controller"] == name]
                    if sel:
                        summary.append({"airframe": airframe, "vehicles": n, "family": family,
                                        "controller": name, **_summary(sel)})
    from policies.bench import machine_state

    result = {"command": command, "wall_s": round(time.monotonic() - started, 1),
              "machine": machine_state(), "seeds": seeds, "large_seeds": few,
              "rows": rows, "summary": summary}
    out.mkdir(parents=True, exist_ok=True)
    (out / "scale.json").write_text(json.dumps(result, indent=1) + "\n")
    (out / "scale.md").write_text(render(result))
    return result


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    from policies.runner import EpisodeResult, summarise

    fields = EpisodeResult.__dataclass_fields__
    results = [EpisodeResult(**{k: v for k, v in r.items() if k in fields}) for r in rows]
    out: dict[str, Any] = summarise(results)
    p50 = [r["filter_p50_ms"] for r in rows if r.get("filter_p50_ms") is not None]
    p99 = [r["filter_p99_ms"] for r in rows if r.get("filter_p99_ms") is not None]
    out["filter_p50_ms"] = max(p50) if p50 else None
    out["filter_p99_ms"] = max(p99) if p99 else None
    return out


def render(result: dict[str, Any]) -> str:
    machine = result.get("machine") or {}
    lines = [
        "# Controllers at swarm size, with and without the safety filter",
        "",
        f"Produced by `{result['command']}` in {result['wall_s']:.0f} s "
        f"({result.get('seeds', '?')} seeds per row, {result.get('large_seeds', '?')} from "
        f"{LARGE_FLEET} vehicles on; load average at the start "
        f"{machine.get('load_avg_1_5_15', '?')}, cores {machine.get('cpu_affinity', '?')}). "
        "Pools of 3N waypoints in a volume growing with "
        "N; antipodal swaps of N vehicles. Means over the seeds; min separation is the "
        "minimum, collisions the sum, unfinished the flights that did not complete in 240 s. "
        "Filter ms: the filter's cost per control tick in those flights (median / 99th "
        "percentile, the worst seed).",
        "",
        "| airframe | vehicles | scenario | controller | runs | completion % | time s | "
        "distance m | min sep m | near-misses | collisions | unfinished | filter ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in result["summary"]:
        lines.append(
            f"| {s['airframe']} | {s['vehicles']} | {s['family']} | {s['controller']} | "
            f"{s['runs']} | {100 * s['completion']:.1f} | {s['mission_time_s']:.1f} | "
            f"{s['distance_m']:.1f} | {s['min_separation_m']:.2f} | {s['near_misses']:.1f} | "
            f"{int(s['collisions'])} | {s['unfinished']} | {_cost(s)} |")
    return "\n".join(lines) + "\n"


def _cost(row: dict[str, Any]) -> str:
    if row.get("filter_p50_ms") is None:
        return "-"
    return f"{row['filter_p50_ms']:.2f} / {row['filter_p99_ms']:.2f}"


def _scale(args: argparse.Namespace) -> int:
    command = "swarmlink " + shlex.join(sys.argv[sys.argv.index("eval"):]) \
        if "eval" in sys.argv else "swarmlink eval scale"
    run_scale_study(Path(args.out), args.controllers, args.sizes, args.seeds, args.airframes,
                    command, args.large_seeds)
    print((Path(args.out) / "scale.md").read_text(), end="")
    return 0


def add_eval_subcommands(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``scale`` under the program's ``eval`` group."""
    p = kinds.add_parser("scale", help="controllers at 2 to 200 vehicles, both airframes, "
                         "with and without the safety filter",
                         formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="benchmarks/controller")
    p.add_argument("--controllers", nargs="+", default=list(EVAL_CONTROLLERS),
                   choices=list(EVAL_CONTROLLERS), help=EVAL_CONTROLLER_HELP)
    p.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    p.add_argument("--seeds", type=int, default=2, help="seeds per row below 100 vehicles")
    p.add_argument("--large-seeds", type=int, default=1,
                   help=f"seeds per row from {LARGE_FLEET} vehicles on")
    p.add_argument("--airframes", nargs="+", default=["quad", "nano"], choices=["quad", "nano"])
    p.set_defaults(func=_scale)
