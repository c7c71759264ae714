"""Command-line registration of the controller commands.

The composition root (``server.cli``) owns the program and its command
groups; ``add_bench_subcommands(kinds)`` adds ``controller`` to its ``bench``
group. Every parser's ``func`` takes the parsed arguments and returns an exit
code; ``print`` lives here only.
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
from pathlib import Path

from policies import CONTROLLER_HELP, EVAL_CONTROLLER_HELP, EVAL_CONTROLLERS, REPORT_ORDER


def _command_line(group: str, kind: str, argv: list[str] | None = None) -> str:
    """The command as typed when it was a ``GROUP KIND`` call, else empty."""
    argv = sys.argv if argv is None else argv
    if group in argv and kind in argv:
        return f"swarmlink {shlex.join(argv[argv.index(group) :])}"
    return ""


def _pin(cpu: int | None) -> None:
    if cpu is None:
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        raise SystemExit(f"swarmlink: error: cannot pin to CPU {cpu}: {exc.strerror}") from None


def _bench_controller(args: argparse.Namespace) -> int:
    from policies.bench import BenchConfig, run_controller_benchmark

    _pin(args.cpu)
    cfg = BenchConfig(
        sizes=tuple(args.sizes),
        inference_sizes=tuple(args.inference_sizes),
        controllers=tuple(args.controllers),
        model=args.model,
        blocks=args.blocks,
        block_steps=args.block_steps,
        resets=args.resets,
        seed=args.seed,
        policy=args.policy,
    )
    out = Path(args.out)
    run_controller_benchmark(
        out, cfg, progress=not args.no_progress, command=_command_line("bench", "controller")
    )
    print((out / "controller.md").read_text(), end="")
    return 0


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_bench_subcommands(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``controller`` under the program's ``bench`` group."""
    p = kinds.add_parser(
        "controller",
        help="environment vs bare physics speed, resets, controller inference",
        description="Speed of the training environment against the bare physics of the same "
        "fleet, reset time, and each controller's batched evaluation time per control tick.",
    )
    p.add_argument("--out", default="benchmarks/controller", help="where the JSON and .md go")
    p.add_argument(
        "--sizes",
        nargs="+",
        type=_positive,
        default=[6, 20],
        help="fleet sizes of the environment and physics figures",
    )
    p.add_argument("--inference-sizes", nargs="+", type=_positive, default=[6, 20, 50])
    p.add_argument(
        "--controllers",
        nargs="+",
        default=list(REPORT_ORDER),
        choices=list(REPORT_ORDER),
        help=CONTROLLER_HELP,
    )
    p.add_argument("--model", default="quad", choices=["quad", "nano"], help="airframe")
    p.add_argument(
        "--blocks",
        type=_positive,
        default=7,
        help="alternating environment/physics blocks (median reported)",
    )
    p.add_argument("--block-steps", type=_positive, default=40, help="control steps per block")
    p.add_argument("--resets", type=_positive, default=30)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--policy", default=None, help="PPO policy file to time (default: the shipped one)"
    )
    p.add_argument("--cpu", type=int, default=None, help="pin the run to this CPU core")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_bench_controller)


def _train_controller(args: argparse.Namespace) -> int:
    import logging

    from policies.ppo import PolicyFileError
    from policies.train import TrainConfig, command_line, export_checkpoint, parse_fleets, train

    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    if args.export:
        try:
            changed = {k: v for k, v in (("gate", args.gate), ("handback", args.handback))
                       if v is not None}
            meta = export_checkpoint(Path(args.export), ship=args.ship, command=command_line(),
                                     best=args.best, evaluate=not args.no_eval,
                                     action=changed or None)
        except FileNotFoundError as exc:
            print(f"swarmlink train controller: error: {exc}", file=sys.stderr)
            return 2
        shipped = " and shipped it as the default policy" if args.ship else ""
        print(f"exported {meta['steps']} steps from {args.export}{shipped}")
        return 0
    try:
        parse_fleets(args.fleets)
    except ValueError as exc:
        print(f"swarmlink train controller: error: {exc}", file=sys.stderr)
        return 2
    if args.steps < 1 or (args.time_limit_min is not None and not args.time_limit_min > 0):
        print(
            "swarmlink train controller: error: --steps and --time-limit-min must be positive",
            file=sys.stderr,
        )
        return 2
    cfg = TrainConfig(
        total_steps=args.steps,
        seed=args.seed,
        fleets=args.fleets,
        neighbours=args.neighbours,
        autopilot_hz=args.autopilot_hz,
        time_limit_min=args.time_limit_min,
        threads=args.threads,
        checkpoint_every=args.checkpoint_every,
        eval_every=args.eval_every,
        bc_steps=args.bc_steps,
        critic_warmup_rollouts=args.critic_warmup,
        learning_rate=args.learning_rate,
        near_miss_penalty=args.near_miss_penalty,
        action_base=args.action_base,
        log_std_init=args.log_std_init,
        shield=args.shield,
        safety_filter=args.safety_filter,
        density_curriculum=args.density_curriculum,
        init_from=args.init_from,
        init_policy=args.init_policy,
        gate=args.gate or 0.0,
        handback=args.handback or 0.0,
    )
    run_dir = Path(args.resume) if args.resume else Path(args.out)
    try:
        meta = train(cfg, run_dir, resume=bool(args.resume), command=command_line(),
                     ship=args.ship, eval_policy=not args.no_eval)
    except (FileNotFoundError, PolicyFileError) as exc:
        print(f"swarmlink train controller: error: {exc}", file=sys.stderr)
        return 2
    done = (f"trained {meta['steps']} steps in {meta['wall_time_s']:.0f} s; policy in "
            f"{run_dir / 'policy'}")
    stopped = meta.get("stopped_by_signal")
    if stopped:
        print(f"{done}; stopped by {stopped} (checkpoint saved: --resume {run_dir} continues)")
        return 128 + int(getattr(signal.Signals, stopped))
    final = meta["evaluation"]["ppo"].get("all")
    if final:
        done += (f"; eval completion {final['completion']:.2f}, near-misses "
                 f"{final['near_misses']:.1f}, collisions {int(final['collisions'])}")
    print(done)
    return 0


def add_train_subcommands(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``controller`` under the program's ``train`` group."""
    import time

    p = kinds.add_parser(
        "controller",
        help="train the PPO swarm controller (stable-baselines3)",
        description="Train the shared-weights PPO controller on the in-process simulation "
        "(the SITL's physics and autopilot) over a mix of fleets. Checkpoints, TensorBoard "
        "logs and task-metric evaluations go to the run directory; --resume continues a "
        "stopped run; --ship installs the result as the server's default policy.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--steps",
        type=int,
        default=3_000_000,
        help="vehicle-steps to train for (one per vehicle per 0.1 s tick)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--fleets",
        default="quad:2,quad:4,quad:6,quad:10,nano:4,nano:8",
        help="simulated fleets, AIRFRAME:VEHICLES comma-separated",
    )
    p.add_argument("--neighbours", type=int, default=6, help="K nearest neighbours observed")
    p.add_argument(
        "--autopilot-hz",
        type=float,
        default=120.0,
        help="onboard controller rate while training (evaluation flies 240 Hz)",
    )
    p.add_argument(
        "--time-limit-min",
        type=float,
        default=None,
        help="wall-clock budget; training stops there and exports what it has",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads (more than one thrashes when the cores are shared)",
    )
    p.add_argument(
        "--bc-steps",
        type=int,
        default=0,
        help="vehicle-steps of ORCA demonstrations to clone the actor from before PPO",
    )
    p.add_argument("--learning-rate", type=float, default=3e-4, help="PPO learning rate")
    p.add_argument(
        "--near-miss-penalty",
        type=float,
        default=-1.0,
        help="reward per neighbour inside the near-miss distance, per step",
    )
    p.add_argument(
        "--critic-warmup",
        type=int,
        default=0,
        help="rollouts after cloning that train only the critic",
    )
    p.add_argument(
        "--action-base",
        choices=["guidance", "orca"],
        default="guidance",
        help="what the learned correction is added to: the guidance law, or ORCA (a zero "
        "correction then flies ORCA, and training improves on it)",
    )
    p.add_argument(
        "--log-std-init", type=float, default=-0.8, help="initial log standard deviation of "
        "the action noise while training"
    )
    p.add_argument(
        "--shield", action="store_true", help="pass the policy's set-points through ORCA, in "
        "training as in flight: the correction can speed a vehicle up or steer it, but not "
        "into a neighbour"
    )
    p.add_argument(
        "--safety-filter", action="store_true", help="fly every training step behind the "
        "safety filter the server puts under every controller (policies/safety.py), so the "
        "policy learns corrections that work with it; periodic evaluations fly behind it too"
    )
    p.add_argument(
        "--density-curriculum", type=float, default=0.0, metavar="SHARE", help="raise the "
        "traffic density from sparse to full over this share of the run (0: full from the "
        "start)"
    )
    p.add_argument(
        "--gate", type=float, default=None, metavar="NEAR_MISSES", help="traffic gate: the "
        "correction applies in full while another vehicle is (or within 2 s will be) closer "
        "than this many near-miss distances and fades out at twice that, so a vehicle alone "
        "flies the action base exactly; 0 (default) applies it everywhere; with --export, "
        "replaces the trained value (recorded in the metadata)"
    )
    p.add_argument(
        "--handback", type=float, default=None, metavar="NEAR_MISSES", help="hand-back "
        "distance: while another vehicle is (or within 2 s will be) closer than this many "
        "near-miss distances the correction fades out, gone at one near-miss distance, so "
        "the action base resolves the conflict; 0 (default) turns it off; with --export, "
        "replaces the trained value (recorded in the metadata)"
    )
    p.add_argument(
        "--init-policy", metavar="POLICY", default=None, help="start the actor and the "
        "observation statistics from a policy file (e.g. policies/trained/ppo_swarm); the "
        "critic starts fresh, so pair it with --critic-warmup"
    )
    p.add_argument(
        "--init-from", metavar="RUN_DIR", default=None, help="start from RUN_DIR's latest "
        "checkpoint (weights and normalisation) instead of a fresh network, under this "
        "run's settings (fine-tuning)"
    )
    p.add_argument("--checkpoint-every", type=int, default=100_000)
    p.add_argument("--eval-every", type=int, default=200_000)
    p.add_argument(
        "--out", default=f"data/train/ppo-{time.strftime('%Y%m%d-%H%M%S')}", help="run directory"
    )
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        default=None,
        help="continue the run in RUN_DIR from its latest checkpoint",
    )
    p.add_argument(
        "--ship",
        action="store_true",
        help="copy the trained policy to policies/trained/ (the server's default)",
    )
    p.add_argument(
        "--export",
        metavar="RUN_DIR",
        default=None,
        help="train nothing: export RUN_DIR's latest checkpoint as a policy (with --ship, "
        "as the default)",
    )
    p.add_argument(
        "--no-eval",
        action="store_true",
        help="skip the task-metric evaluations before and after training (quick checks; the "
        "periodic ones still follow --eval-every)",
    )
    p.add_argument(
        "--best",
        action="store_true",
        help="with --export: the run's best periodic evaluation instead of its latest checkpoint",
    )
    p.set_defaults(func=_train_controller)


def _eval_controller(args: argparse.Namespace) -> int:
    from policies.evaluate import EvalConfig, run_evaluation

    near = {"quad": args.near_miss_quad, "nano": args.near_miss_nano}
    cfg = EvalConfig(
        scenarios=tuple(args.scenarios),
        controllers=tuple(args.controllers),
        seeds=args.seeds,
        waypoints=tuple(args.waypoints),
        speed_nano_mps=args.speed_nano,
        speed_quad_mps=args.speed_quad,
        near_miss_m=near,
        max_time_s=args.max_time,
        policy=args.policy,
        plot_scenario=args.plot_scenario,
    )
    out = Path(args.out)
    try:
        run_evaluation(
            out,
            cfg,
            progress=not args.no_progress,
            command=_command_line("eval", "controller"),
            keep=args.keep,
        )
    except ValueError as exc:  # bad request or policy file (PolicyFileError)
        print(f"swarmlink eval controller: error: {exc}", file=sys.stderr)
        return 2
    print((out / "controller_eval.md").read_text(), end="")
    return 0


def add_eval_subcommands(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``controller`` under the program's ``eval`` group."""
    p = kinds.add_parser(
        "controller",
        help="the thesis's protocol, antipodal swaps and the dense pool, per controller",
        description="Fly the thesis's waypoint pools (6 nano quads; small and large bound; "
        "distance and sequential assignment), antipodal swaps (6, 12, 20 quads) and the dense "
        "pool with each controller; write a markdown table with the thesis's figures beside "
        "ours, JSON with every run, and plots. The defaults are a subset that runs in minutes; "
        "the full protocol is --seeds 10 --waypoints 20 60 100 200 500.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--out", default="benchmarks/controller", help="where the report goes")
    p.add_argument(
        "--scenarios",
        nargs="+",
        default=["thesis", "swap", "dense"],
        help="families (thesis, swap, dense) and/or names such as small-20-distance, swap-12",
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        default=list(EVAL_CONTROLLERS),
        choices=list(EVAL_CONTROLLERS),
        help=EVAL_CONTROLLER_HELP,
    )
    p.add_argument("--seeds", type=_positive, default=2, help="seeds 0..N-1 per row")
    p.add_argument(
        "--waypoints",
        nargs="+",
        type=_positive,
        default=[20, 60],
        help="pool sizes of the thesis family",
    )
    p.add_argument("--speed-nano", type=float, default=2.0, help="nano speed limit [m/s]")
    p.add_argument("--speed-quad", type=float, default=5.0, help="quad speed limit [m/s]")
    p.add_argument("--near-miss-quad", type=float, default=1.5, help="[m, centre to centre]")
    p.add_argument("--near-miss-nano", type=float, default=0.3, help="[m, centre to centre]")
    p.add_argument(
        "--max-time",
        type=float,
        default=None,
        help="cap of every flight [s] (default 60 s + 4 s per waypoint)",
    )
    p.add_argument("--policy", default=None, help="PPO policy file (default: the shipped one)")
    p.add_argument(
        "--plot-scenario",
        default=None,
        help="scenario whose seed-0 flights are plotted (default: the first swap)",
    )
    p.add_argument(
        "--keep",
        action="store_true",
        help="keep the runs already in OUT/controller_eval.json and fly only the "
        "missing ones (e.g. add a controller)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_eval_controller)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m policies.cli train controller ...``."""
    parser = argparse.ArgumentParser(prog="python -m policies.cli")
    groups = parser.add_subparsers(dest="command", required=True)
    train = groups.add_parser("train", help="training")
    add_train_subcommands(train.add_subparsers(dest="train_kind", required=True))
    bench = groups.add_parser("bench", help="benchmarks")
    add_bench_subcommands(bench.add_subparsers(dest="bench_kind", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
