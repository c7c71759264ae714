"""Tables and plots of the allocation benchmark (markdown, matplotlib Agg)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

from missions.metrics import WEIGHTS

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

COLUMNS = (("matching_degree", "matching", 3), ("total_distance_m", "range [m]", 1),
           ("makespan_s", "makespan [s]", 1), ("total_time_s", "total time [s]", 1),
           ("completion_rate", "completion", 3), ("completion_rel", "compl./max", 3),
           ("short", "short of max", 2), ("wall_time_s", "wall [s]", 2),
           ("call_s", "call [s]", 2), ("memory_mb", "memory [MB]", 0),
           ("gap_ref", "gap ref [%]", 2), ("gap_best", "gap best [%]", 2),
           ("gap_bound", "gap bound [%]", 2))
"""Summary columns (key, header, digits); ``call_s`` and ``memory_mb`` only where measured."""
GAP_NOTE = ("Gaps are lexicographic: a run is compared on `S = U + alpha + beta` only with a "
            "plan (or bound) that does as many tasks; runs that do fewer are counted *short*, "
            "runs that do more *ahead* (an unproven reference can be beaten), outside the "
            "mean.")


def _gap_cell(stats: Mapping[str, float], key: str, digits: int) -> str:
    notes = [f"{int(stats[f'{key}_{side}'])} {side}" for side in ("short", "ahead")
             if stats.get(f"{key}_{side}", 0)]
    cell = _cell(stats, key, digits)
    return cell + (f" ({', '.join(notes)})" if notes else "")


def _cell(stats: Mapping[str, float], key: str, digits: int) -> str:
    if key not in stats:
        return "-"
    return f"{stats[key]:.{digits}f} ± {stats[key + '_sd']:.{digits}f}"


def command_line(command: str) -> str:
    """Markdown: the first line of the report, the command that produced it."""
    return f"Produced by `{command}`\n\n"


def summary_table(summary: Mapping[str, Mapping[str, Mapping[str, float]]]) -> str:
    """Markdown: one table per scale, one row per method (mean ± sd)."""
    lines = [GAP_NOTE, ""]
    measured = {k for methods in summary.values() for s in methods.values() for k in s}
    columns = [c for c in COLUMNS if c[0] not in ("call_s", "memory_mb") or c[0] in measured]
    for scale, methods in summary.items():
        runs = int(next(iter(methods.values()))["runs"])
        lines += [f"### {scale} ({runs} seeds)", "",
                  "| method | " + " | ".join(c[1] for c in columns) + " | all constraints |",
                  "|---" * (len(columns) + 2) + "|"]
        for method, stats in methods.items():
            cells = [(_gap_cell if key.startswith("gap_") else _cell)(stats, key, digits)
                     for key, _, digits in columns]
            share = f"{100 * stats['constraints_ok_share']:.0f}%"
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {share} |")
        lines.append("")
    return "\n".join(lines)


def reference_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per scale how often the reference proved its answer, and how fast."""
    ref = [r for r in rows if r["method"] == "reference"]
    if not ref:
        return ""
    lines = ["### reference (CP-SAT): proofs and solve times", "",
             "| scale | runs | optimum proven | max done proven | wall mean [s] "
             "| wall max [s] | wall mean, proven runs [s] | bound gap mean [%] | hinted by |",
             "|---|---|---|---|---|---|---|---|---|"]
    for scale in dict.fromkeys(r["scale"] for r in ref):
        group = [r for r in ref if r["scale"] == scale]
        info = [r.get("info", {}) for r in group]
        proven = [r for r, i in zip(group, info, strict=True) if i.get("proven")]
        walls = [r["wall_time_s"] for r in group]
        offset = WEIGHTS.alpha + WEIGHTS.beta
        gaps = [100 * (i["utility_bound"] - r["utility"]) / (i["utility_bound"] + offset)
                for r, i in zip(group, info, strict=True) if "utility_bound" in i]
        proven_wall = statistics.fmean(r["wall_time_s"] for r in proven) if proven else math.nan
        lines.append(
            f"| {scale} | {len(group)} | {len(proven)}/{len(group)} "
            f"| {sum(bool(i.get('max_done_proven')) for i in info)}/{len(group)} "
            f"| {statistics.fmean(walls):.2f} | {max(walls):.2f} "
            f"| {proven_wall:.2f} | {statistics.fmean(gaps) if gaps else math.nan:.2f} "
            f"| {', '.join(sorted({str(i.get('hint', '-')) for i in info}))} |")
    return "\n".join(lines) + "\n"


def long_budget_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per scale, budget and method the gap to the best known plan (mean ± sd)."""
    if not rows:
        return ""
    lines = ["### longer budgets: gap to the best known plan per instance", "",
             "Best known: the best plan of the instance over the reference (unhinted) and "
             "every run at every budget; gaps on the score `U + alpha + beta`, only for runs "
             "that do as many tasks (the others are counted short of best).", "",
             "| scale | budget [s] | method | runs | gap best [%] | gap best max [%] "
             "| runs within 1% | short of best | compl./max | wall [s] | all constraints |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = dict.fromkeys((r["scale"], r["budget_s"], r["method"]) for r in rows)
    for scale, budget, method in keys:
        group = [r for r in rows if (r["scale"], r["budget_s"], r["method"])
                 == (scale, budget, method)]
        gaps = [float(r["gap_best"]) for r in group if "gap_best" in r]
        rel = [float(r["completion_rel"]) for r in group]
        walls = [float(r["wall_time_s"]) for r in group]
        sd = statistics.stdev(gaps) if len(gaps) > 1 else 0.0
        ok = statistics.fmean(float(r["constraints_ok"]) for r in group)
        mean = f"{statistics.fmean(gaps):.2f} ± {sd:.2f}" if gaps else "-"
        worst = f"{max(gaps):.2f}" if gaps else "-"
        lines.append(
            f"| {scale} | {budget:g} | {method} | {len(group)} | {mean} | {worst} "
            f"| {sum(g <= 1.0 for g in gaps)}/{len(group)} | {len(group) - len(gaps)} "
            f"| {statistics.fmean(rel):.3f} "
            f"| {statistics.fmean(walls):.2f} | {100 * ok:.0f}% |")
    return "\n".join(lines) + "\n"


def pool_table(pools: list[dict[str, Any]]) -> str:
    """Markdown: mean total distance and makespan per pool size and method."""
    if not pools:
        return ""
    methods = list(dict.fromkeys(r["method"] for r in pools))
    lines = ["### waypoint pools (total distance [m] / makespan [s] / wall [s], mean)", "",
             "| waypoints | " + " | ".join(methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for n in dict.fromkeys(r["waypoints"] for r in pools):
        cells = []
        for m in methods:
            group = [r for r in pools if r["waypoints"] == n and r["method"] == m]
            dist = statistics.fmean(r["total_distance_m"] for r in group)
            span = statistics.fmean(r["makespan_s"] for r in group)
            wall = statistics.fmean(r["wall_time_s"] for r in group)
            cells.append(f"{dist:.0f} / {span:.0f} / {wall:.2f}")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def scatter(rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """The paper's range-time scatter, one PNG per scale, one point per run."""
    paths = []
    for scale in dict.fromkeys(r["scale"] for r in rows):
        fig, ax = plt.subplots(figsize=(7, 5))
        for method in dict.fromkeys(r["method"] for r in rows):
            group = [r for r in rows if r["scale"] == scale and r["method"] == method]
            ax.scatter([r["total_distance_m"] for r in group],
                       [r["total_time_s"] for r in group], label=method, s=14)
        ax.set_xlabel("total range [m]")
        ax.set_ylabel("total time [s]")
        ax.set_title(f"range vs time, {scale}")
        ax.legend(fontsize=7)
        path = out_dir / f"range_time_{scale}.png"
        fig.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(fig)
        paths.append(path)
    return paths
