"""The allocation benchmark: every allocator on the paper's scales, and waypoint pools.

Per scale and seed one instance (:func:`missions.scenarios.paper_scenario`);
every method gets the same wall-clock budget (``time_limits``, per scale),
except ``reference``, the yardstick, which gets ``reference_limits``. Gaps
are measured on the positive score ``S = U + alpha + beta`` (in [0, 1], see
:mod:`missions.metrics`): ``gap_ref`` against the reference's plan,
``gap_best`` against the best plan any method found for that instance.
Completion is reported absolute, relative to the most tasks any method
completed (the reference's maximum, proven where ``max_done_proven``) and as
``short``, the tasks short of that maximum; methods rank lexicographically,
``short`` first, then the gap. ``gap_bound`` is the gap to the reference's
proven upper bound on ``S`` (only on instances where the reference proved
the maximum completion and reached it). The reference is hinted by the
``game`` equilibria up to 20 tasks and by a short ``lns`` search above.

An optional section (``--long-budgets``, off by default) gives ``routing``
and ``lns`` the same longer budgets (:data:`LONG_BUDGETS`) on a few seeds and
measures each run's gap against the best known plan of its instance: the
reference's, or any run's at any budget.
"""

from __future__ import annotations

import json
import logging
import shlex
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from missions.allocators import allocate, allocator_names
from missions.bench_report import (
    command_line,
    long_budget_table,
    pool_table,
    reference_table,
    scatter,
    summary_table,
)
from missions.metrics import WEIGHTS
from missions.scenarios import paper_scenario, waypoint_pool

log = logging.getLogger(__name__)

TIME_LIMITS = {"small": 1.0, "medium": 1.0, "large": 5.0}
"""Budget of every method per scale [s]."""
REFERENCE_LIMITS = {"small": 10.0, "medium": 20.0, "large": 30.0}
"""Budget of the reference solver per scale [s]."""
LONG_BUDGETS = {"medium": (5.0, 30.0), "large": (30.0,)}
"""Per scale the equal budgets of the longer-budgets section [s]."""
LONG_METHODS = ("routing", "lns")
"""The methods the longer-budgets section compares."""
POOL_SIZES = (20, 60, 100, 200, 500)
POOL_METHODS = ("mtsp", "mtsp_makespan", "hungarian", "sequential")
POOL_ONLY = {"mtsp", "mtsp_makespan"}
KEYS = ("matching_degree", "matching_degree_done", "total_distance_m", "makespan_s",
        "total_time_s", "completion_rate", "utility", "wall_time_s")


def _score(metrics: dict[str, Any]) -> float:
    return metrics["utility"] + WEIGHTS.alpha + WEIGHTS.beta


def run_instance(scale: str, seed: int, methods: list[str], limit_s: float,
                 reference_s: float) -> list[dict[str, Any]]:
    """Run every method on one instance; rows with metrics, info and gaps."""
    mission = paper_scenario(scale, seed)
    rows: list[dict[str, Any]] = []
    for method in methods:
        budget = reference_s if method == "reference" else limit_s
        plan = allocate(mission, method, seed=seed, time_limit_s=budget)
        rows.append({"scale": scale, "seed": seed, "method": method,
                     **plan.metrics, "info": plan.info})
    best = max(rows, key=lambda r: (r["tasks_done"], r["utility"]))
    ref = next((r for r in rows if r["method"] == "reference"), None)
    max_done = max(r["tasks_done"] for r in rows)
    bound = None
    if ref is not None and "utility_bound" in ref["info"] and ref["tasks_done"] == max_done:
        bound = ref["info"]["utility_bound"] + WEIGHTS.alpha + WEIGHTS.beta
    for r in rows:
        r["completion_rel"] = r["tasks_done"] / max_done if max_done else 1.0
        r["short"] = max_done - r["tasks_done"]
        r["gap_best"] = 100 * (_score(best) - _score(r)) / _score(best)
        if ref is not None:
            r["gap_ref"] = 100 * (_score(ref) - _score(r)) / _score(ref)
        if bound is not None:
            r["gap_bound"] = 100 * (bound - _score(r)) / bound
    return rows


def summarise(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Per scale and method: mean and sd of each metric, and shares."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for scale in dict.fromkeys(r["scale"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            group = [r for r in rows if r["scale"] == scale and r["method"] == method]
            if not group:
                continue
            stats: dict[str, float] = {"runs": len(group)}
            for key in (*KEYS, "completion_rel", "short", "gap_ref", "gap_best", "gap_bound"):
                values = [float(r[key]) for r in group if key in r]
                if values:
                    stats[key] = statistics.fmean(values)
                    stats[key + "_sd"] = statistics.stdev(values) if len(values) > 1 else 0.0
            stats["constraints_ok_share"] = statistics.fmean(
                float(r["constraints_ok"]) for r in group)
            out.setdefault(scale, {})[method] = stats
    return out


def run_pool_benchmark(sizes: tuple[int, ...] = POOL_SIZES, seeds: int = 3,
                       vehicles: int = 5, time_limit_s: float = 5.0,
                       progress: bool = True) -> list[dict[str, Any]]:
    """mtsp against hungarian and sequential on plain waypoint pools."""
    rows = []
    jobs = [(n, s) for n in sizes for s in range(seeds)]
    for n, seed in tqdm(jobs, desc="pools", disable=not progress):
        mission = waypoint_pool(n, vehicles, seed)
        for method in POOL_METHODS:
            plan = allocate(mission, method, seed=seed, time_limit_s=time_limit_s)
            rows.append({"waypoints": n, "seed": seed, "method": method, **plan.metrics})
    return rows


def bench_command(
    out_dir: Path | str, seeds: int = 10, scales: Sequence[str] = ("small", "medium", "large"),
    methods: Sequence[str] | None = None, time_limit_s: float | None = None,
    reference_time_s: float | None = None, pool_seeds: int = 3, *,
    long_budgets: bool = False,
) -> str:
    """The canonical ``swarmlink bench allocation`` command for these options.

    ``--out`` and ``--seeds`` are always given; the rest only where they differ
    from the command's defaults.
    """
    argv = ["swarmlink", "bench", "allocation", "--out", str(out_dir), "--seeds", str(seeds)]
    if tuple(scales) != ("small", "medium", "large"):
        argv += ["--scales", *scales]
    if methods:
        argv += ["--methods", *methods]
    if time_limit_s is not None:
        argv += ["--time-limit", f"{time_limit_s:g}"]
    if reference_time_s is not None:
        argv += ["--reference-time-limit", f"{reference_time_s:g}"]
    if pool_seeds != 3:
        argv += ["--pool-seeds", str(pool_seeds)]
    if long_budgets:
        argv += ["--long-budgets"]
    return shlex.join(argv)


def run_allocation_benchmark(
    out_dir: Path, seeds: int = 10, scales: tuple[str, ...] = ("small", "medium", "large"),
    methods: list[str] | None = None, time_limit_s: float | None = None,
    progress: bool = True, reference_time_s: float | None = None, pool_seeds: int = 3,
    pool_sizes: tuple[int, ...] = POOL_SIZES, command: str | None = None,
) -> dict[str, Any]:
    """Run the benchmark and write ``allocation.md``, ``allocation.json`` and plots.

    ``time_limit_s`` / ``reference_time_s`` override the per-scale budgets [s];
    ``pool_seeds = 0`` skips the waypoint-pool part. ``command`` is the command
    line stated on the first line of ``allocation.md`` (default: the canonical
    ``swarmlink bench allocation`` command with these options).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = methods or [m for m in allocator_names() if m not in POOL_ONLY]
    rows: list[dict[str, Any]] = []
    jobs = [(scale, seed) for scale in scales for seed in range(seeds)]
    for scale, seed in tqdm(jobs, desc="allocation", disable=not progress):
        limit = time_limit_s if time_limit_s is not None else TIME_LIMITS[scale]
        ref = reference_time_s if reference_time_s is not None else REFERENCE_LIMITS[scale]
        rows += run_instance(scale, seed, chosen, limit, ref)
    (out_dir / "allocation.json").write_text(json.dumps({"runs": rows}, indent=1, default=str))
    pools = run_pool_benchmark(pool_sizes, pool_seeds, progress=progress) if pool_seeds else []
    summary = summarise(rows)
    result: dict[str, Any] = {
        "summary": summary, "runs": rows, "pools": pools,
        "budgets": {"methods_s": time_limit_s or TIME_LIMITS,
                    "reference_s": reference_time_s or REFERENCE_LIMITS}}
    (out_dir / "allocation.json").write_text(json.dumps(result, indent=1, default=str))
    if command is None:
        command = bench_command(out_dir, seeds, scales, methods, time_limit_s,
                                reference_time_s, pool_seeds)
    table = (command_line(command) + summary_table(summary) + "\n" + reference_table(rows)
             + "\n" + pool_table(pools))
    (out_dir / "allocation.md").write_text(table)
    scatter(rows, out_dir)
    log.info("benchmark written to %s", out_dir)
    return result


def run_long_budget_instance(scale: str, seed: int, budgets: Sequence[float],
                             methods: Sequence[str] = LONG_METHODS,
                             reference_s: float | None = None) -> list[dict[str, Any]]:
    """Each method at each budget on one instance, gaps against its best known plan."""
    mission = paper_scenario(scale, seed)
    ref_s = reference_s if reference_s is not None else REFERENCE_LIMITS[scale]
    plan = allocate(mission, "reference", seed=seed, time_limit_s=ref_s)
    rows: list[dict[str, Any]] = [{"scale": scale, "seed": seed, "method": "reference",
                                   "budget_s": ref_s, **plan.metrics, "info": plan.info}]
    for budget in budgets:
        for method in methods:
            plan = allocate(mission, method, seed=seed, time_limit_s=budget)
            rows.append({"scale": scale, "seed": seed, "method": method, "budget_s": budget,
                         **plan.metrics, "info": plan.info})
    best = max(rows, key=lambda r: (r["tasks_done"], r["utility"]))
    for r in rows:
        r["completion_rel"] = r["tasks_done"] / best["tasks_done"] if best["tasks_done"] else 1.0
        r["gap_best"] = 100 * (_score(best) - _score(r)) / _score(best)
        r["best_method"] = best["method"]
    return rows


def run_long_budgets(
    out_dir: Path, seeds: int = 5, budgets: dict[str, tuple[float, ...]] | None = None,
    methods: Sequence[str] = LONG_METHODS, progress: bool = True,
    reference_time_s: float | None = None, command: str | None = None,
) -> dict[str, Any]:
    """The longer-budgets section: write ``long_budgets.md`` and ``long_budgets.json``.

    ``budgets`` maps each scale to its budgets [s] (default :data:`LONG_BUDGETS`);
    ``command`` is stated on the first line of ``long_budgets.md``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = budgets or LONG_BUDGETS
    rows: list[dict[str, Any]] = []
    jobs = [(scale, seed) for scale in chosen for seed in range(seeds)]
    for scale, seed in tqdm(jobs, desc="long budgets", disable=not progress):
        rows += run_long_budget_instance(scale, seed, chosen[scale], methods, reference_time_s)
    result: dict[str, Any] = {"budgets_s": chosen, "methods": list(methods), "runs": rows}
    (out_dir / "long_budgets.json").write_text(json.dumps(result, indent=1, default=str))
    if command is None:
        command = bench_command(out_dir, seeds, long_budgets=True)
    (out_dir / "long_budgets.md").write_text(command_line(command) + long_budget_table(rows))
    log.info("longer-budgets section written to %s", out_dir)
    return result
