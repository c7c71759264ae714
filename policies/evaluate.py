"""`swarmlink eval controller`: the thesis's protocol and the crossing tests, per controller.

Scenario families:

* ``thesis``: the thesis's waypoint pools, 6 nano quads, small bound
  ((-5, -5, 0.5), (5, 5, 5)) and large bound ((-20, -20, 0.5), (20, 20, 10)),
  20/60/100/200/500 waypoints, ``distance`` and ``sequential`` assignment;
* ``swap``: antipodal swaps of N = 6, 12, 20 and 50 quads (every path crosses the centre);
* ``dense``: 6 quads (the server's 1.5 kg airframe) and 60 waypoints in the
  small bound, starting 2.5 near-miss distances apart. With nano quads it
  would be the thesis's own small-bound 60-waypoint pool; with the quad the
  same volume is crowded, which is what this row is for.

Every (scenario, controller, seed) is one flight through `policies.runner.run_episode`
(the training loop's own simulation: late, noisy telemetry, wind, mass
changes, all seeded). The report puts the thesis's reference figures beside
ours and writes a markdown table, JSON with every run, and plots.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from policies import EVAL_CONTROLLERS, FILTER_SUFFIX, PPO_CONTROLLERS
from policies.base import Controller
from policies.bench import machine_state, make_controller
from policies.pool import LARGE_BOUND, SMALL_BOUND
from policies.runner import EpisodeResult, run_episode, summarise
from policies.scenarios import Scenario, antipodal_scenario, pool_scenario
from policies.sim import NEAR_MISS_M, SimConfig, SwarmSim

THESIS_DISTANCE_MODE: dict[tuple[str, int], tuple[float, float]] = {
    ("small", 20): (76.63, 22.89),
    ("small", 60): (207.24, 64.60),
    ("small", 100): (321.73, 105.41),
    ("small", 200): (328.31, 120.13),
    ("small", 500): (527.40, 210.27),
    ("large", 20): (354.61, 77.78),
    ("large", 100): (886.10, 238.82),
    ("large", 500): (2248.70, 661.00),
}
"""The thesis's (distance flown [m], mission time [s]), mean of 10 runs, 6 drones,
distance mode. It reports sequential mode as 2-12x worse, without a table."""

BOUNDS = {"small": SMALL_BOUND, "large": LARGE_BOUND}
WAYPOINT_COUNTS = (20, 60, 100, 200, 500)
MODES = ("distance", "sequential")
SWAP_SIZES = (6, 12, 20, 50)
FAMILIES = ("thesis", "swap", "dense")


@dataclass(frozen=True)
class EvalScenario:
    """One row of the protocol: how to build its scenario for a seed, and what it is."""

    name: str
    family: str
    airframe: str
    build: Callable[[int], Scenario] = field(repr=False, compare=False)
    bound: str = ""
    waypoints: int = 0
    mode: str = "distance"
    max_time_s: float = 300.0


@dataclass(frozen=True)
class EvalConfig:
    """What one evaluation flies. The defaults are the wall-clock-friendly subset."""

    scenarios: tuple[str, ...] = ("thesis", "swap", "dense")
    """Family names and/or scenario names (see `protocol`)."""
    controllers: tuple[str, ...] = EVAL_CONTROLLERS
    seeds: int = 2
    waypoints: tuple[int, ...] = (20, 60)
    speed_nano_mps: float = 2.0
    speed_quad_mps: float = 5.0
    near_miss_m: dict[str, float] = field(default_factory=lambda: dict(NEAR_MISS_M))
    """Near-miss distance per airframe [m, centre to centre]."""
    max_time_s: float | None = None
    """Cap of every flight [s]; None: 60 s + 4 s per waypoint (swaps 60 s)."""
    policy: str | None = None
    """PPO policy file; None: the shipped one."""
    plot_scenario: str | None = None
    """Whose seed-0 flight the trajectory plot shows; None: the first swap (or first scenario)."""


def protocol(cfg: EvalConfig) -> list[EvalScenario]:
    """Every scenario of the families and names in ``cfg.scenarios``, in protocol order."""
    cap = cfg.max_time_s
    every: list[EvalScenario] = []
    for bound in BOUNDS:
        for w in sorted(set(WAYPOINT_COUNTS) | set(cfg.waypoints)):
            for mode in MODES:
                every.append(EvalScenario(
                    f"{bound}-{w}-{mode}", "thesis", "nano",
                    _pool_builder(w, bound, mode, cfg.speed_nano_mps),
                    bound, w, mode, cap or 60.0 + 4.0 * w,
                ))  # fmt: skip
    for n in SWAP_SIZES:
        every.append(EvalScenario(
            f"swap-{n}", "swap", "quad", _swap_builder(n, cfg.speed_quad_mps), "", n,
            "distance", cap or 60.0,
        ))  # fmt: skip
    spacing = 2.5 * cfg.near_miss_m["quad"]
    every.append(EvalScenario(
        "dense", "dense", "quad",
        lambda s: pool_scenario(6, 60, SMALL_BOUND, "distance", s, cfg.speed_quad_mps, spacing),
        "small", 60, "distance", cap or 60.0 + 4.0 * 60,
    ))  # fmt: skip
    known = {s.name for s in every}
    for item in cfg.scenarios:
        if item not in FAMILIES and item not in known:
            raise ValueError(
                f"unknown scenario {item!r}; use a family ({', '.join(FAMILIES)}) or one of "
                f"{', '.join(sorted(known))}"
            )
    chosen = set(cfg.scenarios)

    def wanted(s: EvalScenario) -> bool:
        in_family = s.family in chosen and (s.family != "thesis" or s.waypoints in cfg.waypoints)
        return in_family or s.name in chosen

    return [s for s in every if wanted(s)]


def learned(name: str) -> bool:
    """Whether the controller ``name`` (filtered or not) is a PPO policy."""
    return name.removesuffix(FILTER_SUFFIX) in PPO_CONTROLLERS


def _pool_builder(w: int, bound: str, mode: str, speed: float) -> Callable[[int], Scenario]:
    return lambda seed: pool_scenario(6, w, BOUNDS[bound], mode, seed, speed)


def _swap_builder(n: int, speed: float) -> Callable[[int], Scenario]:
    return lambda seed: antipodal_scenario(n, max_speed_mps=speed, seed=seed)


def _check(cfg: EvalConfig) -> None:
    for name in cfg.controllers:
        if name not in EVAL_CONTROLLERS:
            raise ValueError(
                f"unknown controller {name!r}; choose from {', '.join(EVAL_CONTROLLERS)}")
    if cfg.seeds < 1:
        raise ValueError(f"seeds must be at least 1, got {cfg.seeds}")
    bad = [w for w in cfg.waypoints if w < 1]
    if bad:
        raise ValueError(f"waypoint counts must be positive, got {bad}")


def run_evaluation(
    out_dir: Path,
    cfg: EvalConfig,
    progress: bool = True,
    command: str = "",
    keep: bool = False,
) -> dict[str, Any]:
    """Fly the protocol; write ``controller_eval.md``, ``.json`` and the plots into ``out_dir``.

    With ``keep``, the runs already in ``out_dir/controller_eval.json`` (flown
    with the same speeds, near-miss distances and time cap) stay, only the
    missing (scenario, controller, seed) flights are flown, and the report
    covers them all: a controller can be added to an earlier evaluation.
    """
    _check(cfg)
    previous = _previous(out_dir, cfg) if keep else None
    if previous and any(learned(c) for c in cfg.controllers):
        current = policy_id(cfg.policy)
        previous["runs"] = [
            r for r in previous["runs"]
            if not learned(r["controller"]) or r.get("policy_id") == current
        ]
    scenarios = protocol(cfg)
    done = (
        {(r["name"], r["controller"], r["seed"]) for r in previous["runs"]} if previous else set()
    )
    plot_name = cfg.plot_scenario or next(
        (s.name for s in scenarios if s.family == "swap"), scenarios[0].name if scenarios else ""
    )
    todo = [(sc, name, seed) for sc in scenarios for name in cfg.controllers
            for seed in range(cfg.seeds) if (sc.name, name, seed) not in done]  # fmt: skip
    policy = policy_id(cfg.policy) if any(learned(t[1]) for t in todo) else None
    tracks: dict[str, Any] = {}
    if previous and previous["trajectories"]["scenario"] == plot_name:
        tracks.update(previous["trajectories"]["by_controller"])
    runs, new_tracks = _fly_all(todo, cfg, plot_name, progress)
    for row in runs:
        if learned(row["controller"]):
            row["policy_id"] = policy
    runs = [*(previous["runs"] if previous else []), *runs]
    tracks.update(new_tracks)
    names = list(dict.fromkeys([*(r["name"] for r in runs), *(s.name for s in scenarios)]))
    counts = tuple(sorted({*cfg.waypoints, *(r["n_waypoints"] for r in runs)}))
    every = protocol(replace(cfg, scenarios=tuple(names), waypoints=counts))
    ran = {r["controller"] for r in runs}
    result = {
        "commands": [*(previous["commands"] if previous else []), command],
        "config": asdict(cfg),
        "machine": machine_state(),
        "thesis_distance_mode": [
            {"bound": b, "waypoints": w, "distance_m": d, "mission_time_s": t}
            for (b, w), (d, t) in THESIS_DISTANCE_MODE.items()
        ],
        "summary": summary_rows(every, [c for c in EVAL_CONTROLLERS if c in ran], runs),
        "runs": runs,
        "trajectories": {"scenario": plot_name, "seed": 0, "by_controller": tracks},
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "controller_eval.json").write_text(json.dumps(result, indent=1) + "\n")
    (out_dir / "controller_eval.md").write_text(render_markdown(result))
    plot(result, out_dir)
    return result


def _fly_all(
    todo: list[tuple[EvalScenario, str, int]], cfg: EvalConfig, plot_name: str, progress: bool
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Fly every (scenario, controller, seed); one simulation per airframe and fleet size."""
    from tqdm import tqdm

    airframes = {t[0].airframe for t in todo}
    controllers = {(c, a): make_controller(c, a, cfg.policy)
                   for c in {t[1] for t in todo} for a in airframes}  # fmt: skip
    sims: dict[tuple[str, int], SwarmSim] = {}
    runs: list[dict[str, Any]] = []
    tracks: dict[str, Any] = {}
    try:
        with tqdm(total=len(todo), disable=not progress, desc="eval controller") as bar:
            for sc, name, seed in todo:
                bar.set_postfix_str(f"{sc.name} {name}")
                record = sc.name == plot_name and seed == 0
                flight = _fly(sc, controllers[(name, sc.airframe)], seed, cfg, sims, record)
                runs.append(_row(sc, seed, flight))
                if record:
                    tracks[name] = flight.trajectories
                bar.update(1)
    finally:
        for sim in sims.values():
            sim.close()
    return runs, tracks


def policy_id(policy: str | Path | None) -> str:
    """Short content hash of a PPO policy's weights (default: the shipped policy).

    Runs of another policy are flown again under ``keep``, so a retrained
    policy never inherits its predecessor's figures.
    """
    import hashlib

    from policies.ppo import DEFAULT_POLICY, PolicyFileError

    base = Path(policy) if policy is not None else DEFAULT_POLICY
    weights = base.with_suffix(".pt")
    if not weights.is_file():
        raise PolicyFileError(f"policy file {weights} not found")
    return hashlib.sha256(weights.read_bytes()).hexdigest()[:12]


_MUST_MATCH = ("speed_nano_mps", "speed_quad_mps", "near_miss_m", "max_time_s")


def _previous(out_dir: Path, cfg: EvalConfig) -> dict[str, Any] | None:
    """The earlier evaluation in ``out_dir``, if any; refused when flown under other settings."""
    path = out_dir / "controller_eval.json"
    if not path.is_file():
        return None
    try:
        old = json.loads(path.read_text())
        old_cfg, old["runs"], old["trajectories"] = old["config"], old["runs"], old["trajectories"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not an evaluation report ({exc})") from None
    mine = asdict(cfg)
    for key in _MUST_MATCH:
        if old_cfg.get(key) != mine[key]:
            raise ValueError(
                f"{path} was flown with {key}={old_cfg.get(key)!r}, this run has "
                f"{mine[key]!r}; use another --out or the same setting"
            )
    old.setdefault("commands", [])
    return old  # type: ignore[no-any-return]


def _fly(
    sc: EvalScenario,
    controller: Controller,
    seed: int,
    cfg: EvalConfig,
    sims: dict[tuple[str, int], SwarmSim],
    record: bool,
) -> EpisodeResult:
    scenario = sc.build(seed)
    key = (sc.airframe, scenario.n_vehicles)
    if key not in sims:
        sim_cfg = SimConfig(model=sc.airframe, near_miss_m=cfg.near_miss_m[sc.airframe])
        sims[key] = SwarmSim(scenario.n_vehicles, sim_cfg, seed)
    return run_episode(controller, scenario, sims[key], max_time_s=sc.max_time_s, seed=seed,
                       record_trajectories=record)  # fmt: skip


def _row(sc: EvalScenario, seed: int, result: EpisodeResult) -> dict[str, Any]:
    row = result.as_dict()
    row.update(name=sc.name, family=sc.family, airframe=sc.airframe, bound=sc.bound,
               mode=sc.mode, n_waypoints=sc.waypoints, seed=seed)  # fmt: skip
    return row


def summary_rows(
    scenarios: Sequence[EvalScenario], controllers: Iterable[str], runs: list[dict[str, Any]]
) -> list[dict[str, Any]]:
    """Per (scenario, controller): means over seeds (`policies.runner.summarise`) and labels."""
    out = []
    for sc in scenarios:
        ref = THESIS_DISTANCE_MODE.get((sc.bound, sc.waypoints)) if sc.family == "thesis" else None
        for name in controllers:
            mine = [r for r in runs if r["name"] == sc.name and r["controller"] == name]
            if not mine:
                continue
            stats = summarise([_as_result(r) for r in mine])
            out.append({
                "name": sc.name, "family": sc.family, "airframe": sc.airframe,
                "bound": sc.bound, "waypoints": sc.waypoints, "mode": sc.mode,
                "controller": name, **stats,
                "thesis_distance_m": ref[0] if ref and sc.mode == "distance" else None,
                "thesis_time_s": ref[1] if ref and sc.mode == "distance" else None,
            })  # fmt: skip
    return out


_RESULT_FIELDS = set(EpisodeResult.__dataclass_fields__)


def _as_result(row: dict[str, Any]) -> EpisodeResult:
    return EpisodeResult(**{k: v for k, v in row.items() if k in _RESULT_FIELDS})


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


METRIC_HEADER = ["runs", "completion %", "failures", "distance m", "time s", "min sep m",
                 "near-misses", "collisions", "unfinished"]  # fmt: skip


def _metrics(s: dict[str, Any]) -> list[str]:
    return [
        str(s.get("runs", 0)), _fmt(100.0 * s["completion"], 1), _fmt(s["failed"], 1),
        _fmt(s["distance_m"], 1),
        _fmt(s["mission_time_s"], 1), _fmt(s["min_separation_m"], 2), _fmt(s["near_misses"], 1),
        _fmt(s["collisions"], 0), str(s["unfinished"]),
    ]  # fmt: skip


def render_markdown(result: dict[str, Any]) -> str:
    """The thesis table (reference beside ours), the crossing/dense table and the targets."""
    cfg, summary = result["config"], result["summary"]
    lines = ["# Controller evaluation", ""]
    commands = [c for c in result.get("commands", []) if c]
    if commands:
        lines += ["Commands:", "", *(f"    {c}" for c in commands), ""]
    lines += [
        "Means over the seeds of each row (`runs`); min separation is the minimum and "
        "collisions the sum over them. Near-miss distance: "
        + ", ".join(f"{a} {d} m" for a, d in cfg["near_miss_m"].items())
        + f". Load average at the end: {result['machine']['load_avg_1_5_15']}.",
        "",
    ]
    thesis = [s for s in summary if s["family"] == "thesis"]
    if thesis:
        lines += ["## The thesis's waypoint pools (6 nano quads)", ""]
        lines += _table(
            ["bound", "waypoints", "mode", "controller", "thesis distance m", "thesis time s",
             *METRIC_HEADER],
            ([s["bound"], str(s["waypoints"]), s["mode"], s["controller"],
              _fmt(s["thesis_distance_m"], 2), _fmt(s["thesis_time_s"], 2), *_metrics(s)]
             for s in thesis),
        )  # fmt: skip
        lines += ["", "The thesis reports distance mode only (sequential: 2-12x worse).", ""]
    other = [s for s in summary if s["family"] != "thesis"]
    if other:
        lines += ["## Crossings and the dense pool", ""]
        lines += _table(
            ["scenario", "airframe", "controller", *METRIC_HEADER],
            ([s["name"], s["airframe"], s["controller"], *_metrics(s)] for s in other),
        )
        lines.append("")
    lines += _targets(summary)
    lines += filter_targets(summary)
    return "\n".join(lines) + "\n"


def _targets(summary: list[dict[str, Any]]) -> list[str]:
    """The issue's targets for each learned controller against ``guidance`` and ``orca``."""
    by = {(s["name"], s["controller"]): s for s in summary}
    names = list(dict.fromkeys(s["name"] for s in summary))
    rows = []
    for name in names:
        gd, orca = by.get((name, "guidance")), by.get((name, "orca"))
        for learned in PPO_CONTROLLERS:
            ppo = by.get((name, learned))
            if ppo is None or gd is None:
                continue
            fewer = (100.0 * (1.0 - ppo["near_misses"] / gd["near_misses"])
                     if gd["near_misses"] > 0 else None)  # fmt: skip
            rows.append([
                name, learned, _fmt(100.0 * ppo["completion"], 1),
                _fmt(fewer, 0) if fewer is not None else "- (guidance has none)",
                _fmt(orca["near_misses"], 1) if orca else "-", _fmt(ppo["near_misses"], 1),
                _fmt(ppo["collisions"], 0), _percent_over(ppo, gd), _percent_over(ppo, orca),
            ])  # fmt: skip
    if not rows:
        return []
    return ["## PPO against the targets", "",
            "Targets: 100% completion, >= 90% fewer near-misses than guidance and no more than "
            "orca, zero collisions, mission time within 10% of guidance.", "",
            *_table(["scenario", "controller", "completion %",
                     "near-misses fewer than guidance %", "orca near-misses", "near-misses",
                     "collisions", "time vs guidance %", "time vs orca %"], rows), ""]  # fmt: skip


def filter_targets(summary: list[dict[str, Any]]) -> list[str]:
    """Each controller behind the filter against the safety issue's targets: no near-miss,
    no collision, every waypoint; time no worse than orca behind the same filter."""
    by = {(s["name"], s["controller"]): s for s in summary}
    names = list(dict.fromkeys(s["name"] for s in summary))
    rows = []
    for name in names:
        orca, gd = by.get((name, "orca" + FILTER_SUFFIX)), by.get((name, "guidance"))
        for ctrl in EVAL_CONTROLLERS:
            row = by.get((name, ctrl))
            if row is None or not ctrl.endswith(FILTER_SUFFIX):
                continue
            met = (row["completion"] >= 1.0 and row["near_misses"] == 0
                   and row["collisions"] == 0 and row["unfinished"] == 0)
            faster = (orca is None or ctrl == "orca" + FILTER_SUFFIX
                      or row["mission_time_s"] <= orca["mission_time_s"] + 1e-9)
            rows.append([name, ctrl, _fmt(100.0 * row["completion"], 1),
                         _fmt(row["near_misses"], 1), _fmt(row["collisions"], 0),
                         _fmt(row["min_separation_m"], 2), _fmt(row["mission_time_s"], 1),
                         _percent_over(row, orca), _percent_over(row, gd),
                         "yes" if met and faster else "no"])
    if not rows:
        return []
    return ["## Behind the safety filter, against the targets", "",
            "Targets: 0 near-misses, 0 collisions, 100% completion; mission time no more than "
            "orca+filter's (and within 10% of guidance in open pools).", "",
            *_table(["scenario", "controller", "completion %", "near-misses", "collisions",
                     "min sep m", "time s", "time vs orca+filter %", "time vs guidance %",
                     "met"], rows), ""]


def _percent_over(row: dict[str, Any], baseline: dict[str, Any] | None) -> str:
    """Mission time of ``row`` over ``baseline``'s [%], or "-" without a baseline."""
    if baseline is None or baseline["mission_time_s"] <= 0:
        return "-"
    return _fmt(100.0 * (row["mission_time_s"] / baseline["mission_time_s"] - 1.0), 0)


def plot(result: dict[str, Any], out_dir: Path) -> list[Path]:
    """``trajectories.png`` (one flight per controller) and ``pool_scaling.png``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    traj = result["trajectories"]
    if traj["by_controller"]:
        items = list(traj["by_controller"].items())
        fig, axes = plt.subplots(1, len(items), figsize=(5 * len(items), 5), squeeze=False)
        for ax, (name, tracks) in zip(axes[0], items, strict=True):
            for track in tracks:
                if not track:
                    continue
                xs, ys = [p[0] for p in track], [p[1] for p in track]
                ax.plot(xs, ys, lw=1.0)
                ax.plot(xs[0], ys[0], "o", ms=3, color="k")
            ax.set_title(f"{name}: {traj['scenario']} (seed {traj['seed']})")
            ax.set_xlabel("east [m]")
            ax.set_ylabel("north [m]")
            ax.set_aspect("equal", adjustable="datalim")
        fig.tight_layout()
        written.append(out_dir / "trajectories.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    thesis = [s for s in result["summary"] if s["family"] == "thesis"]
    if thesis:
        written.append(_plot_scaling(plt, thesis, out_dir / "pool_scaling.png"))
    return written


def _plot_scaling(plt: Any, thesis: list[dict[str, Any]], path: Path) -> Path:
    bounds = list(dict.fromkeys(s["bound"] for s in thesis))
    fig, axes = plt.subplots(2, len(bounds), figsize=(6 * len(bounds), 8), squeeze=False)
    for col, bound in enumerate(bounds):
        rows = [s for s in thesis if s["bound"] == bound]
        for r, (key, ref_key, label) in enumerate(
            (("distance_m", "thesis_distance_m", "distance flown [m]"),
             ("mission_time_s", "thesis_time_s", "mission time [s]"))
        ):  # fmt: skip
            ax = axes[r][col]
            for ctrl in dict.fromkeys(s["controller"] for s in rows):
                for mode, style in (("distance", "-o"), ("sequential", "--s")):
                    pts = sorted((s["waypoints"], s[key]) for s in rows
                                 if s["controller"] == ctrl and s["mode"] == mode)  # fmt: skip
                    if pts:
                        ax.plot(*zip(*pts, strict=True), style, label=f"{ctrl} {mode}", ms=4)
            ref = sorted({(s["waypoints"], s[ref_key]) for s in rows if s[ref_key] is not None})
            if ref:
                ax.plot(*zip(*ref, strict=True), "k*", ms=10, label="thesis (distance)")
            counts = sorted({s["waypoints"] for s in rows})
            ax.set_xscale("log")
            ax.set_xticks(counts, [str(c) for c in counts])
            ax.minorticks_off()
            ax.set_xlabel("waypoints")
            ax.set_ylabel(label)
            ax.set_title(f"{bound} bound")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
