"""The allocation benchmark: every allocator on the paper's scales, and waypoint pools.

Per scale and seed one instance (:func:`missions.scenarios.paper_scenario`);
every method gets the same wall-clock budget (``time_limits``, per scale),
except ``reference``, the yardstick, which gets ``reference_limits``. Gaps
are measured on the positive score ``S = U + alpha + beta`` (in [0, 1], see
:mod:`missions.metrics`): ``gap_ref`` against the reference's plan,
``gap_best`` against the best plan any method found for that instance.
``gap_bound`` against the reference's proven upper bound on ``S`` (where it
proved the maximum number of done tasks). Completion is reported absolute,
relative to the most tasks any method completed and as ``short``, the tasks
short of that maximum.

Every gap is lexicographic, completion first: a run is compared on ``S`` only
with a plan (or bound) that does as many tasks. A run that does fewer is
counted *short* of it, one that does more *ahead* of it (an unproven
reference can be beaten), and neither enters the mean; so a gap never hides
a lost task. The reference is hinted by ``reference_hint`` (default
``"none"``): a method that the benchmark also scores may not hint it, so the
yardstick owes nothing to what it judges (the report says which hint it had).

``memory=True`` runs every method in a fresh process
(:class:`missions.bench_run.Isolated`) and reports its peak memory and the
whole call's time (``call_s``: scheduling and scoring included), as the
scale study (``40x40``, ``80x80``, ``200x200``) needs.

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
from collections.abc import Callable, Sequence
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
from missions.bench_run import Isolated, run_here
from missions.metrics import WEIGHTS
from missions.model import Mission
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
        "total_time_s", "completion_rate", "utility", "wall_time_s", "call_s", "memory_mb",
        "peak_rss_mb")
GAPS = ("gap_ref", "gap_best", "gap_bound")
Runner = Callable[[Mission, str, int, float, dict[str, Any] | None], dict[str, Any]]
"""Runs one method on one mission: :func:`missions.bench_run.run_here` or an isolated one."""


def _score(metrics: dict[str, Any]) -> float:
    return metrics["utility"] + WEIGHTS.alpha + WEIGHTS.beta


def run_instance(scale: str, seed: int, methods: list[str], limit_s: float,
                 reference_s: float, reference_hint: str = "none",
                 runner: Runner = run_here) -> list[dict[str, Any]]:
    """Run every method on one instance; rows with metrics, info and gaps."""
    mission = paper_scenario(scale, seed)
    rows: list[dict[str, Any]] = []
    for method in methods:
        budget = reference_s if method == "reference" else limit_s
        options = {"hint": reference_hint} if method == "reference" else None
        rows.append({"scale": scale, "seed": seed, "method": method,
                     **runner(mission, method, seed, budget, options)})
    add_gaps(rows)
    return rows


def add_gaps(rows: list[dict[str, Any]]) -> None:
    """Completion against the most done, and the lexicographic gaps (module docstring)."""
    best = max(rows, key=lambda r: (r["tasks_done"], r["utility"]))
    ref = next((r for r in rows if r["method"] == "reference"), None)
    max_done = max(r["tasks_done"] for r in rows)
    info = ref["info"] if ref is not None else {}
    for r in rows:
        r["completion_rel"] = r["tasks_done"] / max_done if max_done else 1.0
        r["short"] = max_done - r["tasks_done"]
        _lex_gap(r, "best", best["tasks_done"], _score(best))
        if ref is not None:
            _lex_gap(r, "ref", ref["tasks_done"], _score(ref))
        if info.get("max_done_proven") and "utility_bound" in info:
            bound = float(info["utility_bound"]) + WEIGHTS.alpha + WEIGHTS.beta
            _lex_gap(r, "bound", int(info["max_done"]), bound)


def _lex_gap(row: dict[str, Any], name: str, done: float, score: float) -> None:
    """``gap_<name>`` [%] on ``S`` where ``row`` did as many tasks, else short or ahead."""
    if row["tasks_done"] < done:
        row[f"gap_{name}_vs"] = "short"
    elif row["tasks_done"] > done:
        row[f"gap_{name}_vs"] = "ahead"
    else:
        row[f"gap_{name}"] = 100 * (score - _score(row)) / score


def summarise(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Per scale and method: mean and sd of each metric, and shares."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for scale in dict.fromkeys(r["scale"] for r in rows):
        for method in dict.fromkeys(r["method"] for r in rows):
            group = [r for r in rows if r["scale"] == scale and r["method"] == method]
            if not group:
                continue
            stats: dict[str, float] = {"runs": len(group)}
            for key in (*KEYS, "completion_rel", "short", *GAPS):
                values = [float(r[key]) for r in group if key in r]
                if values:
                    stats[key] = statistics.fmean(values)
                    stats[key + "_sd"] = statistics.stdev(values) if len(values) > 1 else 0.0
            for key in GAPS:
                for side in ("short", "ahead"):
                    stats[f"{key}_{side}"] = sum(r.get(f"{key}_vs") == side for r in group)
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
    long_budgets: bool = False, reference_hint: str = "none", memory: bool = False,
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
    if reference_hint != "none":
        argv += ["--reference-hint", reference_hint]
    if memory:
        argv += ["--memory"]
    return shlex.join(argv)


def check_hint(reference_hint: str, methods: Sequence[str]) -> None:
    """Refuse a reference hint from a method the benchmark scores."""
    if "reference" not in methods or reference_hint == "none":
        return
    hinters = ("game", "lns") if reference_hint == "auto" else (reference_hint,)
    scored = sorted(set(hinters) & set(methods))
    if scored:
        raise ValueError(f"the reference would be hinted by {', '.join(scored)}, which the "
                         f"benchmark also scores; hint it from another method or 'none'")


def run_allocation_benchmark(
    out_dir: Path, seeds: int = 10, scales: tuple[str, ...] = ("small", "medium", "large"),
    methods: list[str] | None = None, time_limit_s: float | None = None,
    progress: bool = True, reference_time_s: float | None = None, pool_seeds: int = 3,
    pool_sizes: tuple[int, ...] = POOL_SIZES, command: str | None = None,
    reference_hint: str = "none", memory: bool = False,
) -> dict[str, Any]:
    """Run the benchmark and write ``allocation.md``, ``allocation.json`` and plots.

    ``time_limit_s`` / ``reference_time_s`` override the per-scale budgets [s];
    ``pool_seeds = 0`` skips the waypoint-pool part. ``command`` is the command
    line stated on the first line of ``allocation.md`` (default: the canonical
    ``swarmlink bench allocation`` command with these options).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = methods or [m for m in allocator_names() if m not in POOL_ONLY]
    check_hint(reference_hint, chosen)
    rows: list[dict[str, Any]] = []
    jobs = [(scale, seed) for scale in scales for seed in range(seeds)]
    with Isolated() if memory else _Here() as place:
        for scale, seed in tqdm(jobs, desc="allocation", disable=not progress):
            limit = time_limit_s if time_limit_s is not None else TIME_LIMITS.get(scale, 5.0)
            ref = (reference_time_s if reference_time_s is not None
                   else REFERENCE_LIMITS.get(scale, 30.0))
            rows += run_instance(scale, seed, chosen, limit, ref, reference_hint, place.run)
    (out_dir / "allocation.json").write_text(json.dumps({"runs": rows}, indent=1, default=str))
    pools = run_pool_benchmark(pool_sizes, pool_seeds, progress=progress) if pool_seeds else []
    summary = summarise(rows)
    result: dict[str, Any] = {
        "summary": summary, "runs": rows, "pools": pools,
        "budgets": {"methods_s": time_limit_s or TIME_LIMITS,
                    "reference_s": reference_time_s or REFERENCE_LIMITS},
        "reference_hint": reference_hint}
    (out_dir / "allocation.json").write_text(json.dumps(result, indent=1, default=str))
    if command is None:
        command = bench_command(out_dir, seeds, scales, methods, time_limit_s,
                                reference_time_s, pool_seeds, reference_hint=reference_hint,
                                memory=memory)
    table = (command_line(command) + summary_table(summary) + "\n" + reference_table(rows)
             + "\n" + pool_table(pools))
    (out_dir / "allocation.md").write_text(table)
    scatter(rows, out_dir)
    log.info("benchmark written to %s", out_dir)
    return result


class _Here:
    """Runs each method in this process (no memory figures): :class:`Isolated`'s shape."""

    def __enter__(self) -> _Here:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    run = staticmethod(run_here)


def run_long_budget_instance(scale: str, seed: int, budgets: Sequence[float],
                             methods: Sequence[str] = LONG_METHODS,
                             reference_s: float | None = None) -> list[dict[str, Any]]:
    """Each method at each budget on one instance, gaps against its best known plan."""
    mission = paper_scenario(scale, seed)
    ref_s = reference_s if reference_s is not None else REFERENCE_LIMITS[scale]
    plan = allocate(mission, "reference", seed=seed, time_limit_s=ref_s,
                    options={"hint": "none"})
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
        _lex_gap(r, "best", best["tasks_done"], _score(best))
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
