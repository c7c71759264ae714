"""Command-line subcommands of the missions package (the presentation layer).

``add_subcommands(subparsers)`` adds ``allocators`` and ``allocate`` to any
argparse program, ``add_bench_subcommands(kinds)`` adds ``allocation`` and
``convergence`` to its ``bench`` group and ``add_train_subcommands(kinds)``
adds ``allocator`` to its ``train`` group; each parser's ``func`` takes the
parsed arguments and returns an exit code.
"""

from __future__ import annotations

import argparse
import json
import logging
import shlex
import sys
from pathlib import Path

from missions.allocators import allocate, allocator_names
from missions.scenarios import SCALES, load_mission


def cmd_allocators() -> str:
    """The registered methods, one per line."""
    return "\n".join(allocator_names())


def cmd_allocate(path: Path, method: str, seed: int = 0, time_limit_s: float | None = None,
                 iterations: int | None = None) -> str:
    """The plan for the mission in ``path`` as JSON (routes with times, and metrics).

    Tasks the plan leaves undone are also written to stderr with their reasons.
    """
    plan = allocate(load_mission(path), method, seed=seed, time_limit_s=time_limit_s,
                    iterations=iterations)
    if plan.undone:
        listed = ", ".join(f"{t} ({why})" for t, why in plan.undone.items())
        print(f"warning: {len(plan.undone)} of {int(plan.metrics['tasks_total'])} tasks "
              f"left undone: {listed}", file=sys.stderr)
    return plan.model_dump_json(indent=2)


def _allocators(args: argparse.Namespace) -> int:
    print(cmd_allocators())
    return 0


def _allocate(args: argparse.Namespace) -> int:
    try:
        print(cmd_allocate(Path(args.mission), args.method, args.seed, args.time_limit,
                           args.iterations))
    except (KeyError, ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


def bench_command_line(args: argparse.Namespace, argv: list[str] | None = None) -> str:
    """The command line of a ``bench allocation`` run, for the report's first line.

    The process's own arguments (``argv``, default ``sys.argv``) when they are a
    ``bench allocation`` call, else the canonical command rebuilt from ``args``.
    """
    from missions.bench import bench_command

    argv = sys.argv if argv is None else argv
    if argv[1:3] == ["bench", "allocation"]:
        prog = ("python -m missions.cli_commands" if Path(argv[0]).name == "cli_commands.py"
                else "swarmlink")
        return f"{prog} {shlex.join(argv[1:])}"
    return bench_command(args.out, args.seeds, args.scales, args.methods, args.time_limit,
                         args.reference_time_limit, args.pool_seeds,
                         long_budgets=bool(getattr(args, "long_budgets", False)),
                         reference_hint=getattr(args, "reference_hint", "none"),
                         memory=bool(getattr(args, "memory", False)))


def _bench(args: argparse.Namespace) -> int:
    from missions.allocators import allocator_names
    from missions.bench import check_hint, run_allocation_benchmark, run_long_budgets

    if getattr(args, "long_budgets", False):
        long = run_long_budgets(Path(args.out), seeds=args.seeds,
                                reference_time_s=args.reference_time_limit,
                                progress=not args.no_progress, command=bench_command_line(args))
        print((Path(args.out) / "long_budgets.md").read_text())
        print(json.dumps({"runs": len(long["runs"]), "out": args.out}))
        return 0

    try:
        check_hint(args.reference_hint, args.methods or allocator_names())
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    result = run_allocation_benchmark(
        Path(args.out), seeds=args.seeds, scales=tuple(args.scales),
        methods=args.methods, time_limit_s=args.time_limit,
        reference_time_s=args.reference_time_limit, pool_seeds=args.pool_seeds,
        progress=not args.no_progress, command=bench_command_line(args),
        reference_hint=args.reference_hint, memory=args.memory)
    print((Path(args.out) / "allocation.md").read_text())
    print(json.dumps({"runs": len(result["runs"]), "out": args.out}))
    return 0


def add_subcommands(subparsers: argparse._SubParsersAction) -> None:
    """Register ``allocators`` and ``allocate``."""
    p = subparsers.add_parser("allocators", help="list the registered allocation methods")
    p.set_defaults(func=_allocators)
    p = subparsers.add_parser("allocate", help="plan a mission JSON file, print the plan")
    p.add_argument("mission", help="path of a mission JSON file")
    p.add_argument("--method", default="lns", help="allocator name (see `allocators`)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit", type=float, default=None,
                   help="wall-clock budget [s], positive and finite")
    p.add_argument("--iterations", type=int, default=None,
                   help="iteration budget of a search method: same seed, same plan anywhere")
    p.set_defaults(func=_allocate)


def _log_progress() -> None:
    """Training runs for minutes to hours: show its episode log lines on stderr."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")


def _convergence(args: argparse.Namespace) -> int:
    from missions.convergence import merge, run_convergence

    _log_progress()

    argv = sys.argv[1:3] == ["bench", "convergence"] and sys.argv[1:]
    command = shlex.join(["swarmlink", *argv]) if argv else shlex.join([
        "swarmlink", "bench", "convergence", "--out", str(args.out), "--seeds", str(args.seeds),
        "--episodes", str(args.episodes), "--scale", args.scale, "--first-seed",
        str(args.first_seed)])
    if args.merge:
        merge(Path(args.out), [Path(p) for p in args.merge], command)
    else:
        run_convergence(Path(args.out), seeds=args.seeds, episodes=args.episodes,
                        scale=args.scale, command=command, first_seed=args.first_seed)
    print((Path(args.out) / "convergence.md").read_text())
    return 0


def add_bench_subcommands(kinds: argparse._SubParsersAction) -> None:
    """Register ``allocation`` and ``convergence`` under the program's ``bench`` group."""
    p = kinds.add_parser("allocation", help="every allocator on the paper's scales "
                                            "(and the scale study: 40x40, 80x80, 200x200)")
    p.add_argument("--out", default="benchmarks/allocation")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--scales", nargs="+", default=["small", "medium", "large"])
    p.add_argument("--methods", nargs="+", default=None)
    p.add_argument("--time-limit", type=float, default=None,
                   help="budget of every method [s] (default per scale: 1, 1, 5)")
    p.add_argument("--reference-time-limit", type=float, default=None,
                   help="budget of the reference [s] (default per scale: 10, 20, 30)")
    p.add_argument("--pool-seeds", type=int, default=3, help="0 skips the waypoint pools")
    p.add_argument("--reference-hint", default="none",
                   help="what hints the reference: none, auto (game/lns) or a method the "
                        "benchmark does not score")
    p.add_argument("--memory", action="store_true",
                   help="run each method in a fresh process; report peak memory and call time")
    p.add_argument("--long-budgets", action="store_true",
                   help="run only the longer-budgets section instead (routing and lns at "
                        "5 and 30 s on medium, 30 s on large; writes long_budgets.md/.json)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_bench)
    p = kinds.add_parser("convergence",
                         help="drl and gmp_drl training curves on one scale (the paper's study)",
                         description="Train drl and gmp_drl on the scale's paper scenario, one "
                                     "run per seed, and write convergence.json, .md and .png "
                                     "(reward per episode, episodes to converge, final reward). "
                                     "Seeds can run in separate processes (--first-seed) and "
                                     "be joined with --merge.")
    p.add_argument("--out", default="benchmarks/allocation", help="output directory")
    p.add_argument("--seeds", type=int, default=5, help="number of seeds (runs per method)")
    p.add_argument("--episodes", type=int, default=2000, help="training episodes per run")
    p.add_argument("--scale", default="large", choices=list(SCALES),
                   help="the paper scale to train on")
    p.add_argument("--first-seed", type=int, default=0, help="seed of the first run")
    p.add_argument("--merge", nargs="+", metavar="JSON",
                   help="instead of training, merge these convergence.json files into --out")
    p.set_defaults(func=_convergence)


def _train(args: argparse.Namespace) -> int:
    from missions.allocators.dqn_train import TrainConfig
    from missions.training import METHODS, train_allocator

    try:
        config = TrainConfig(episodes=args.episodes, seed=args.seed, priors=METHODS[args.method])
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    _log_progress()
    argv = sys.argv[1:3] == ["train", "allocator"] and sys.argv[1:]
    command = shlex.join(["swarmlink", *argv]) if argv else train_command(args)
    meta = train_allocator(args.method, Path(args.out), config, args.scales,
                           args.instances, args.first_seed, command=command)
    print(json.dumps({"out": args.out, "method": args.method, **meta["figures"]}, indent=1))
    return 0


def train_command(args: argparse.Namespace) -> str:
    """The canonical ``swarmlink train allocator`` command for these options."""
    return shlex.join([
        "swarmlink", "train", "allocator", "--method", args.method, "--episodes",
        str(args.episodes), "--seed", str(args.seed), "--scales", *args.scales,
        "--instances", str(args.instances), "--first-seed", str(args.first_seed),
        "--out", str(args.out)])


LEARNED = ("gmp_drl", "drl")
"""The learned allocators (:data:`missions.training.METHODS`; torch loads only when training)."""
TRAIN_FIRST_SEED = 1000
"""Default first training scenario seed (:data:`missions.training.FIRST_SEED`)."""


def add_train_subcommands(kinds: argparse._SubParsersAction) -> None:
    """Register ``allocator`` under the program's ``train`` group."""
    p = kinds.add_parser("allocator", help="train the weights of a learned allocator")
    p.add_argument("--method", choices=LEARNED, default="gmp_drl")
    p.add_argument("--episodes", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scales", nargs="+", default=["small", "medium", "large"])
    p.add_argument("--instances", type=int, default=8, help="training missions per scale")
    p.add_argument("--first-seed", type=int, default=TRAIN_FIRST_SEED,
                   help="scenario seed of the first training mission")
    p.add_argument("--out", default="missions/trained",
                   help="directory for <method>.pt and <method>.json")
    p.set_defaults(func=_train)


def build_parser(prog: str = "missions") -> argparse.ArgumentParser:
    """This package's commands alone: ``allocators``, ``allocate``, ``bench allocation``."""
    parser = argparse.ArgumentParser(prog=prog)
    commands = parser.add_subparsers(dest="command", required=True)
    add_subcommands(commands)
    bench = commands.add_parser("bench", help="benchmarks")
    add_bench_subcommands(bench.add_subparsers(dest="bench_kind", required=True))
    train = commands.add_parser("train", help="training")
    add_train_subcommands(train.add_subparsers(dest="train_kind", required=True))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m missions.cli_commands allocators``."""
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
