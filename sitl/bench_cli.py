"""``swarmlink bench sitl``: the parser entry, light to import (the bench loads on use)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_bench_subcommands(kinds: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``sitl`` under the program's ``bench`` group."""
    p = kinds.add_parser(
        "sitl",
        help="SITL fleet real-time factor against its bare physics; 1 vs 2 processes",
        description="Fly 1, 6, 20 and 50 vehicles (armed, airborne, guided, telemetry on) and "
        "compare their main loop with the same world's bare PyBullet step; then the largest "
        "fleet as --processes 1 and --processes 2.",
    )
    p.add_argument("--out", type=Path, default=Path("benchmarks/sitl"), help="report folder")
    p.add_argument("--short", action="store_true", help="a few seconds in all (for tests)")
    p.add_argument("--sizes", nargs="+", type=_positive, help="fleet sizes (default 1 6 20 50)")
    p.add_argument("--process-vehicles", type=int, help="fleet of the process comparison "
                   "(default 50; 0 skips it)")  # fmt: skip
    p.add_argument("--blocks", type=_positive, help="measured blocks per size (default 7)")
    p.add_argument("--cpu", type=int, help="pin the in-process part to this CPU")
    p.add_argument("--model", choices=["quad", "nano"], default="quad", help="airframe")
    p.add_argument("--control-hz", type=float, help="autopilot rate (default: the fleet's)")
    p.set_defaults(func=_bench_sitl)


def _bench_sitl(args: argparse.Namespace) -> int:
    from sitl.bench import BenchConfig, run_benchmark

    cfg = BenchConfig.short() if args.short else BenchConfig()
    cfg.model, cfg.control_hz = args.model, args.control_hz
    if args.sizes:
        cfg.sizes = list(args.sizes)
    if args.process_vehicles is not None:
        cfg.process_vehicles = args.process_vehicles
    if args.blocks:
        cfg.blocks = args.blocks
    command = "swarmlink bench sitl " + shlex.join(sys.argv[3:] if sys.argv[1:3] == [
        "bench", "sitl"] else [])  # fmt: skip
    run_benchmark(cfg, args.out, command.strip(), cpu=args.cpu)
    return 0
