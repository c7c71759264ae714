"""The ``swarmlink`` command line: the one composition root of the system.

``serve`` runs the mission server, ``sitl`` runs a simulated fleet, ``up``
runs both as separate processes and flies a mission end to end. The server's
modules never import ``sitl``; only the ``sitl`` subcommand here does.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from fastapi import FastAPI

from policies import CONTROLLER_HELP, CONTROLLERS
from server.logs import setup_logging

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
GRACEFUL_SHUTDOWN_S = 3
"""How long uvicorn waits for open requests and streams before cancelling them [s]."""

EPILOG = """\
examples:
  swarmlink up                                  fly the bundled 6-vehicle waypoint mission
  swarmlink up --mission missions/examples/heterogeneous_5x5.json --speedup 10
  swarmlink sitl -n 4 --speedup 1               4 simulated vehicles for a ground station
  swarmlink serve --mavlink udpin:0.0.0.0:14540 the server alone
"""


def _add_serve(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "serve",
        help="run the mission server (REST API + MAVLink)",
        description="Run the FastAPI mission server under uvicorn.",
    )
    p.add_argument("--config", type=Path, help="TOML settings file (see swarmlink.sample.toml)")
    p.add_argument("--host", help="HTTP bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="HTTP port (default 8765)")
    p.add_argument(
        "--mavlink",
        action="append",
        help="MAVLink connection string, repeatable (default udpin:0.0.0.0:14540)",
    )
    p.add_argument(
        "--gcs-router",
        action="append",
        metavar="CONN",
        help="ground-station router endpoint, repeatable: udpin:HOST:PORT listens for ground "
        "stations, udpout:HOST:PORT sends to one that listens (QGroundControl: "
        "udpout:127.0.0.1:14550); default none",
    )
    key = p.add_mutually_exclusive_group()
    key.add_argument(
        "--signing-key",
        metavar="KEY",
        help="MAVLink 2 signing key, as the SITL's --signing-key takes it (64 hex digits or a "
        "passphrase): sign what the server sends, ignore unsigned vehicle traffic",
    )
    key.add_argument("--signing-key-file", type=Path, metavar="FILE", help="the key from a file")
    p.add_argument(
        "--no-token",
        dest="require_token",
        action="store_false",
        default=None,
        help="let anyone who reaches the HTTP port submit, pause and abort (default: a bearer "
        "token, generated into DATA_DIR/api_token on first start)",
    )
    p.add_argument("--data-dir", type=Path, help="where the SQLite database lives (default ./data)")
    p.add_argument("--database-url", help="SQLAlchemy URL instead of the SQLite file")
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        help=f"setpoint controller (default {CONTROLLERS[0]}): {CONTROLLER_HELP}",
    )
    p.add_argument(
        "--near-miss",
        type=float,
        help="near-miss distance [m] for the separation figures and the PPO policy "
        "(default 1.5; 0.3 for nano quads)",
    )
    p.add_argument(
        "--no-safety-filter",
        dest="safety_filter",
        action="store_false",
        default=None,
        help="send the controller's set-points unfiltered (for evaluation only: by default "
        "every set-point passes the safety filter, which keeps each pair apart by the near-miss "
        "distance plus a margin; see the README's Controllers section)",
    )
    p.add_argument(
        "--no-gcs-failsafe",
        dest="gcs_failsafe",
        action="store_false",
        default=None,
        help="do not arm the vehicles' ground-station failsafe before flying them (default: "
        "armed, RTL 3 s after the server's heartbeat stops; for vehicles with their own policy)",
    )
    p.add_argument("--log-level", default="INFO")
    p.add_argument("--log-style", choices=("plain", "json"), default="plain")
    p.set_defaults(func=_serve)


def _exit_on_signal(signum: int, _frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def _serve(args: argparse.Namespace) -> int:
    # Until uvicorn takes the signals over nothing is flying: a stop signal just exits.
    for sig in STOP_SIGNALS:
        signal.signal(sig, _exit_on_signal)
    import uvicorn
    from pydantic import ValidationError

    from server.app import create_app
    from server.serving import Server
    from server.settings import load_settings
    from server.storage import DatabaseUnavailable, check_database

    setup_logging(args.log_level, args.log_style)
    try:
        settings = load_settings(
            args.config,
            host=args.host,
            port=args.port,
            mavlink=args.mavlink,
            data_dir=args.data_dir,
            database_url=args.database_url,
            log_style=args.log_style,
            controller=args.controller,
            near_miss_m=args.near_miss,
            gcs_failsafe=args.gcs_failsafe,
            safety_filter=args.safety_filter,
            gcs_router=args.gcs_router,
            signing_key=args.signing_key,
            signing_key_file=args.signing_key_file,
            require_token=args.require_token,
        )
        _probe_udp([*settings.mavlink, *settings.gcs_router])
        check_database(settings.resolved_database_url())
    except (ValidationError, OSError, ValueError, DatabaseUnavailable) as exc:
        print(f"swarmlink serve: error: {exc}", file=sys.stderr)
        return 2
    app = create_app(settings)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level=args.log_level.lower(),
        log_config=None,
        timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
    )
    server = Server(config, on_stop=lambda: _begin_stop(app))
    server.run()
    return server.exit_code()


def _begin_stop(app: FastAPI) -> None:
    """On a stop signal: refuse new missions, land the fleet, arm nothing, at once."""
    service = getattr(app.state, "service", None)
    if service is not None:
        service.begin_stop()


def _probe_udp(connection_strings: list[str]) -> None:
    """Fail early, with a clear message, when a udpin port is taken."""
    import socket

    from server.mavlink.link import Endpoint

    for text in connection_strings:
        ep = Endpoint.parse(text)
        if ep.mode != "udpin":
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            try:
                probe.bind((ep.host, ep.port))
            except OSError as exc:
                raise OSError(f"cannot listen on {text}: {exc.strerror}") from None


def _add_sitl(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "sitl",
        help="run a simulated fleet (PyBullet + MAVLink)",
        add_help=False,
        description="Run simulated vehicles; see `swarmlink sitl --help`.",
    )
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=lambda a: _sitl(a.rest))


def _sitl(argv: list[str]) -> int:
    from sitl.cli import main as sitl_main

    return sitl_main(argv, prog="swarmlink sitl")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarmlink",
        description="MAVLink swarm mission server with simulated vehicles.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    from server.up import add_up

    add_up(sub)
    _add_serve(sub)
    _add_sitl(sub)
    from missions import cli_commands as missions_cli
    from policies import cli as policies_cli

    missions_cli.add_subcommands(sub)
    bench = sub.add_parser("bench", help="benchmarks (allocation, ...)")
    bench_kinds = bench.add_subparsers(dest="bench_kind", required=True, metavar="KIND")
    missions_cli.add_bench_subcommands(bench_kinds)
    from server import bench as server_bench

    server_bench.add_bench_subcommands(bench_kinds)
    policies_cli.add_bench_subcommands(bench_kinds)
    from policies import filter_bench

    filter_bench.add_bench_subcommand(bench_kinds)
    from sitl import bench_cli as sitl_bench_cli

    sitl_bench_cli.add_bench_subcommands(bench_kinds)
    evaluate = sub.add_parser("eval", help="evaluations (controller, ...)")
    eval_kinds = evaluate.add_subparsers(dest="eval_kind", required=True, metavar="KIND")
    policies_cli.add_eval_subcommands(eval_kinds)
    from policies import scale_study

    scale_study.add_eval_subcommands(eval_kinds)
    train = sub.add_parser("train", help="training (allocator, controller)")
    train_kinds = train.add_subparsers(dest="train_kind", required=True, metavar="KIND")
    missions_cli.add_train_subcommands(train_kinds)
    policies_cli.add_train_subcommands(train_kinds)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["sitl"]:
        return _sitl(argv[1:])
    args = build_parser().parse_args(argv)
    return int(args.func(args))
