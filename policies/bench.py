"""Speed of the controller stack: environment against bare physics, resets, inference.

`swarmlink bench controller` measures, in one run and on the same fleets:

* the training environment (`policies.env.SwarmEnv`): control steps per
  second and simulated seconds per wall second;
* the bare physics of the same fleet (`sitl.physics.World.step` alone, the
  vehicles hovering), in simulated seconds per wall second, and the ratio of
  the two, the share of the physics' own speed the environment keeps;
* reset time (median and 95th percentile);
* every controller's batched evaluation time per control tick.

Environment and physics are timed in alternating blocks and reported as
medians over blocks, so a change of machine load during the run touches both
alike. The load average and CPU affinity are recorded beside the figures.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from policies import PPO_CONTROLLERS, REPORT_ORDER
from policies import make_controller as registry_controller
from policies.base import Controller, FleetObservation
from sitl.physics import PhysicsVariant, World
from sitl.vehicle_models import MODELS

GYM_PYBULLET_DRONES = {
    "sim_s_per_wall_s": {6: 10.0, 20: 3.5},
    "reset_ms": {6: 210.0, 20: 690.0},
    "note": "multi-drone RL env, 240 Hz physics, 30 Hz control, measured on a 2-core machine",
}
"""The issue's reference figures for scale."""

TARGETS = {"env_over_physics": 0.5, "reset_ms": 10.0, "times_gym_pybullet_drones": 3.0}


@dataclass(frozen=True)
class BenchConfig:
    """What one benchmark run measures."""

    sizes: tuple[int, ...] = (6, 20)
    """Fleet sizes of the environment and physics measurements."""
    inference_sizes: tuple[int, ...] = (6, 20, 50)
    controllers: tuple[str, ...] = REPORT_ORDER
    model: str = "quad"
    blocks: int = 7
    """Alternating environment / physics blocks per fleet size (the median is reported)."""
    block_steps: int = 40
    """Control steps per environment block (the physics block flies the same simulated time)."""
    resets: int = 30
    inference_calls: int = 50
    seed: int = 0
    policy: str | None = None
    """PPO policy file to time; None: the shipped one (or an untrained network of its shape)."""


@dataclass
class FleetFigures:
    n_vehicles: int
    env_steps_per_s: float
    env_sim_s_per_wall_s: float
    physics_steps_per_s: float
    physics_sim_s_per_wall_s: float
    env_over_physics: float
    reset_ms_median: float
    reset_ms_p95: float
    env_block_rates: list[float] = field(default_factory=list)
    physics_block_rates: list[float] = field(default_factory=list)


@dataclass
class InferenceFigures:
    controller: str
    n_vehicles: int
    ms_median: float
    ms_p95: float
    note: str = ""


def machine_state() -> dict[str, Any]:
    """Load average, CPU affinity and interpreter: the context every figure needs."""
    load = os.getloadavg()
    return {
        "load_avg_1_5_15": [round(x, 2) for x in load],
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


CONTROLLERS = REPORT_ORDER
"""The controllers of `policies.CONTROLLERS` in report order: the baselines first."""


def make_controller(name: str, model: str, policy: Path | str | None = None) -> Controller:
    """``name`` from the package's registry, set up for airframe ``model``.

    ``policy`` replaces the shipped PPO policy file.
    """
    from policies.sim import NEAR_MISS_M

    return registry_controller(name, NEAR_MISS_M[model], policy)


def _timing_controller(name: str, cfg: BenchConfig) -> tuple[Controller, str]:
    """The controller to time, and a note; an untrained PPO network when none is shipped.

    Inference time depends on the network's shape, not its weights, so a
    checkout without a trained policy still gets a meaningful figure.
    """
    if name not in PPO_CONTROLLERS or cfg.policy is not None:
        return make_controller(name, cfg.model, cfg.policy), ""
    from policies.ppo import PolicyFileError

    try:
        return make_controller(name, cfg.model), "shipped policy"
    except PolicyFileError as exc:
        from policies.observation import ActionSpec, ObservationSpec
        from policies.ppo import ActorPolicy, PPOController, actor_network
        from policies.sim import NEAR_MISS_M

        spec = ObservationSpec()
        policy = ActorPolicy(
            actor_network(spec.size), spec, ActionSpec(), np.zeros(spec.size), np.ones(spec.size)
        )
        return (
            PPOController(policy, near_miss_m=NEAR_MISS_M[cfg.model],
                          shield=PPO_CONTROLLERS[name], name=name),
            f"untrained network of the shipped shape ({exc})",
        )


def _env(n: int, model: str, seed: int) -> Any:
    from policies.env import EnvConfig, SwarmEnv
    from policies.sim import SimConfig

    return SwarmEnv(EnvConfig(n_vehicles=n, sim=SimConfig(model=model)), seed=seed)


def _hover_world(n: int, model: str, physics_hz: float) -> World:
    """``n`` vehicles hovering 3 m apart, motors at hover speed: the physics alone."""
    vm = MODELS[model]
    world = World(physics_hz, PhysicsVariant.PYB_DRAG)
    for i in range(n):
        world.add_vehicle(vm, (3.0 * i, 0.0, 0.0))
        world.reset_vehicle(i, (3.0 * i, 0.0, 3.0), motor_rpm=vm.hover_rpm)
        world.set_motor_speeds(i, [vm.hover_rpm] * 4)
    return world


def _time_env_block(env: Any, steps: int, zero: np.ndarray) -> float:
    """Wall seconds of ``steps`` environment steps, resets (on episode end) excluded."""
    spent = 0.0
    for _ in range(steps):
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(zero)
        spent += time.perf_counter() - t0
        if term or trunc:
            env.reset()
    return spent


def _time_physics_block(world: World, steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        world.step()
    return time.perf_counter() - t0


def bench_fleet(n: int, cfg: BenchConfig, tick: Callable[[], None] | None = None) -> FleetFigures:
    """Environment, physics and reset figures of one fleet size."""
    env = _env(n, cfg.model, cfg.seed)
    sim_cfg = env.config.sim
    world = _hover_world(n, cfg.model, sim_cfg.physics_hz)
    control_dt = 1.0 / sim_cfg.control_hz
    physics_per_step = round(sim_cfg.physics_hz / sim_cfg.control_hz)
    zero = np.zeros((n, 3))
    try:
        env.reset(seed=cfg.seed)
        _time_env_block(env, 5, zero)
        _time_physics_block(world, physics_per_step * 5)
        env_rates, phys_rates = [], []
        for _ in range(cfg.blocks):
            env_rates.append(cfg.block_steps / _time_env_block(env, cfg.block_steps, zero))
            phys_steps = cfg.block_steps * physics_per_step
            phys_rates.append(phys_steps / _time_physics_block(world, phys_steps))
            if tick:
                tick()
        resets = []
        for k in range(cfg.resets):
            t0 = time.perf_counter()
            env.reset(seed=cfg.seed + 1 + k)
            resets.append(time.perf_counter() - t0)
    finally:
        env.close()
        world.close()
    env_rate, phys_rate = float(np.median(env_rates)), float(np.median(phys_rates))
    physics_dt = 1.0 / sim_cfg.physics_hz
    return FleetFigures(
        n_vehicles=n,
        env_steps_per_s=env_rate,
        env_sim_s_per_wall_s=env_rate * control_dt,
        physics_steps_per_s=phys_rate,
        physics_sim_s_per_wall_s=phys_rate * physics_dt,
        env_over_physics=env_rate * control_dt / (phys_rate * physics_dt),
        reset_ms_median=1e3 * float(np.median(resets)),
        reset_ms_p95=1e3 * float(np.percentile(resets, 95)),
        env_block_rates=[round(r, 2) for r in env_rates],
        physics_block_rates=[round(r, 1) for r in phys_rates],
    )


def fleet_observation(n: int, rng: np.random.Generator, span_m: float = 10.0) -> FleetObservation:
    """A plausible airborne fleet of ``n`` (every optional field filled) for timing controllers."""
    pos = np.column_stack([rng.uniform(-span_m, span_m, (n, 2)), rng.uniform(2.0, 5.0, n)])
    return FleetObservation(
        positions=pos,
        velocities=rng.uniform(-2.0, 2.0, (n, 3)),
        targets=np.column_stack([rng.uniform(-span_m, span_m, (n, 2)), rng.uniform(1, 5, n)]),
        max_speed_mps=np.full(n, 3.0),
        vehicle_ids=np.arange(1, n + 1),
        has_target=np.ones(n, dtype=bool),
        attitudes=rng.uniform(-0.1, 0.1, (n, 3)),
        body_rates=rng.uniform(-0.2, 0.2, (n, 3)),
        available=np.full(n, 3 * n),
        completed=np.zeros(n),
    )


def bench_inference(name: str, n: int, cfg: BenchConfig) -> InferenceFigures:
    """Median and p95 time of one batched `setpoints` call for a fleet of ``n``."""
    ctrl, note = _timing_controller(name, cfg)
    rng = np.random.default_rng(cfg.seed + n)
    span = max(5.0, 1.5 * np.sqrt(n))
    observations = [fleet_observation(n, rng, span) for _ in range(cfg.inference_calls)]
    ctrl.reset()
    for obs in observations[:5]:
        ctrl.setpoints(obs)
    times = []
    for obs in observations:
        t0 = time.perf_counter()
        out = ctrl.setpoints(obs)
        times.append(time.perf_counter() - t0)
        if out.shape != (n, 3):
            raise RuntimeError(f"{name} returned shape {out.shape} for {n} vehicles")
    return InferenceFigures(
        name, n, 1e3 * float(np.median(times)), 1e3 * float(np.percentile(times, 95)), note
    )


def run_controller_benchmark(
    out_dir: Path, cfg: BenchConfig, progress: bool = True, command: str = ""
) -> dict[str, Any]:
    """Measure everything in ``cfg``; write ``controller.json`` and ``controller.md``."""
    from tqdm import tqdm

    before = machine_state()
    total = len(cfg.sizes) * cfg.blocks + len(cfg.controllers) * len(cfg.inference_sizes)
    with tqdm(total=total, disable=not progress, desc="bench controller") as bar:
        fleets = [bench_fleet(n, cfg, lambda: bar.update(1)) for n in cfg.sizes]
        inference = []
        for name in cfg.controllers:
            for n in cfg.inference_sizes:
                inference.append(bench_inference(name, n, cfg))
                bar.update(1)
    result = {
        "command": command,
        "config": asdict(cfg),
        "machine_before": before,
        "machine_after": machine_state(),
        "fleets": [asdict(f) for f in fleets],
        "inference": [asdict(i) for i in inference],
        "reference_gym_pybullet_drones": GYM_PYBULLET_DRONES,
        "targets": TARGETS,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "controller.json").write_text(json.dumps(result, indent=2) + "\n")
    (out_dir / "controller.md").write_text(render_markdown(result))
    return result


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def render_markdown(result: dict[str, Any]) -> str:
    """The report: environment vs physics, resets, inference, with the reference and targets."""
    ref = result["reference_gym_pybullet_drones"]
    before, after = result["machine_before"], result["machine_after"]
    lines = [
        "# Controller benchmark",
        "",
        f"Command: `{result['command']}`" if result["command"] else "",
        f"Load average (1/5/15 min) before {before['load_avg_1_5_15']}, after "
        f"{after['load_avg_1_5_15']}; CPUs {before['cpu_affinity']} of {before['cpu_count']}; "
        f"airframe `{result['config']['model']}`; medians over "
        f"{result['config']['blocks']} alternating blocks.",
        "",
        "## Environment against bare physics",
        "",
    ]
    rows = []
    for f in result["fleets"]:
        n = f["n_vehicles"]
        gpd = ref["sim_s_per_wall_s"].get(n, ref["sim_s_per_wall_s"].get(str(n)))
        gpd_reset = ref["reset_ms"].get(n, ref["reset_ms"].get(str(n)))
        rows.append(
            [
                str(n),
                f"{f['env_steps_per_s']:.0f} ({n * f['env_steps_per_s']:.0f})",
                f"{f['env_sim_s_per_wall_s']:.1f}",
                f"{f['physics_sim_s_per_wall_s']:.1f}",
                f"{100 * f['env_over_physics']:.0f}%",
                f"{f['reset_ms_median']:.2f} / {f['reset_ms_p95']:.2f}",
                "-" if gpd is None else f"{gpd} ({f['env_sim_s_per_wall_s'] / gpd:.1f}x)",
                "-" if gpd_reset is None else f"{gpd_reset:.0f}",
            ]
        )
    lines += _table(
        ["vehicles", "env steps/s (vehicle-steps/s)", "env sim s / wall s",
         "physics sim s / wall s", "env / physics", "reset ms (median / p95)",
         "gym-pybullet-drones sim s / wall s", "gym-pybullet-drones reset ms"],
        rows,
    )  # fmt: skip
    t = result["targets"]
    lines += [
        "",
        f"Targets: environment >= {100 * t['env_over_physics']:.0f}% of the bare physics, "
        f"resets < {t['reset_ms']:.0f} ms, >= {t['times_gym_pybullet_drones']:.0f}x "
        "gym-pybullet-drones.",
        "",
        "## Batched controller evaluation per control tick",
        "",
    ]
    sizes = sorted({i["n_vehicles"] for i in result["inference"]})
    names = list(dict.fromkeys(i["controller"] for i in result["inference"]))
    by = {(i["controller"], i["n_vehicles"]): i for i in result["inference"]}
    rows = [
        [name] + [f"{by[(name, n)]['ms_median']:.3f} ({by[(name, n)]['ms_p95']:.3f})"
                  for n in sizes]
        for name in names
    ]  # fmt: skip
    lines += _table(["controller"] + [f"{n} vehicles: ms median (p95)" for n in sizes], rows)
    notes = {i["controller"]: i["note"] for i in result["inference"] if i.get("note")}
    lines += ["", *(f"`{name}`: {note}." for name, note in notes.items())] if notes else []
    return "\n".join(lines) + "\n"
