"""Command line of the simulator: ``python -m sitl`` and ``swarmlink sitl``."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

from sitl import signing
from sitl.fleet import AUTOPILOTS, DEFAULT_HOME, DEFAULT_OUTPUTS, Fleet, FleetConfig, FleetError
from sitl.frames import Home
from sitl.mavlink_endpoint import Address
from sitl.physics import PhysicsVariant
from sitl.vehicle_models import MODELS

logger = logging.getLogger("sitl")

EXIT_USAGE = 2
DEFAULT_DATA_DIR = Path("data") / "sitl"
"""Relative to the working directory, beside the server's default data directory."""
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""Each stops the fleet cleanly, whatever disposition was inherited (SIG_IGN included)."""
SIGNAL_EXIT_BASE = 128
"""A fleet stopped by signal N exits 128 + N, as a shell reports a killed process (and as
``--processes K`` does), so a supervisor can tell a stop from a finished ``--duration``."""


def _address(text: str) -> Address:
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"bad port in {text!r}") from None
    if not 1 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range in {text!r}")
    return (host, number)


def _home(text: str) -> Home:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"home out of range: {text!r}")
    return Home(lat, lon, alt)


def _speedup(text: str) -> float:
    value = float(text)
    if math.isnan(value) or value < 0.0:
        raise argparse.ArgumentTypeError("speed-up must be >= 0 (0 or inf: as fast as possible)")
    return value


def _signing_key(text: str) -> bytes:
    try:
        return signing.key_from_text(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except the None/False of options whose help says it all."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default is None or action.default is False:
            return action.help or ""
        return super()._get_help_string(action) or ""


def build_parser(prog: str = "python -m sitl") -> argparse.ArgumentParser:
    """The argument parser (shared with ``swarmlink sitl``)."""
    home = DEFAULT_HOME
    ap = argparse.ArgumentParser(
        prog=prog,
        description="Simulated ArduCopter quadrotors in one PyBullet world, one MAVLink 2 "
        "UDP endpoint per vehicle.",
        formatter_class=_HelpFormatter,
    )
    ap.add_argument("-n", "--vehicles", type=int, default=6, help="number of vehicles")
    ap.add_argument(
        "--model",
        choices=sorted(MODELS),
        default="quad",
        help="airframe: quad = 1.5 kg X-quad, nano = Crazyflie-class 27 g",
    )
    ap.add_argument(
        "--speedup",
        type=_speedup,
        default=1.0,
        help="sim seconds per wall second; 0 or inf runs as fast as possible",
    )
    ap.add_argument(
        "--sysid-start",
        type=int,
        default=1,
        help="first MAVLink system id; vehicles get start..start+n-1 (<= 250, never 245)",
    )
    ap.add_argument("--bind", default="127.0.0.1", help="host the vehicle sockets bind to")
    ap.add_argument(
        "--base-port",
        type=int,
        default=14580,
        help="vehicle with system id k listens on UDP base-port + k",
    )
    ap.add_argument(
        "--out",
        type=_address,
        action="append",
        metavar="HOST:PORT",
        help="where every vehicle sends its traffic; repeatable (default: "
        + " and ".join(f"{h}:{p}" for h, p in DEFAULT_OUTPUTS)
        + ")",
    )
    ap.add_argument(
        "--no-gcs", action="store_true", help="drop the default ground-station output (port 14550)"
    )
    ap.add_argument(
        "--home",
        type=_home,
        metavar="LAT,LON,ALT",
        default=f"{home.lat_deg},{home.lon_deg},{home.alt_m}",
        help="geodetic origin of the shared local NED frame (deg, deg, m AMSL)",
    )
    ap.add_argument(
        "--spacing",
        type=float,
        default=5.0,
        help="metres between spawn points (rows of 10, by system id)",
    )
    ap.add_argument("--physics-hz", type=float, default=240.0, help="physics step rate")
    ap.add_argument(
        "--control-hz",
        type=float,
        default=240.0,
        help="autopilot rate; must divide the physics rate",
    )
    ap.add_argument(
        "--physics",
        choices=[v.value for v in PhysicsVariant],
        default=PhysicsVariant.PYB_DRAG.value,
        help="aerodynamic effects modelled",
    )
    ap.add_argument(
        "--data-dir",
        type=Path,
        default=DEFAULT_DATA_DIR,
        help="where each vehicle keeps the parameters set on it (sysid-N.parm); '' keeps "
        "them in memory only",
    )
    ap.add_argument(
        "--signing-key",
        type=_signing_key,
        default=None,
        metavar="KEY",
        help="sign MAVLink 2 traffic and accept only signed packets: 64 hex digits, or a "
        "passphrase (hashed as MAVProxy's 'signing setup' does)",
    )
    ap.add_argument(
        "--autopilot",
        choices=list(AUTOPILOTS),
        default="ardupilot",
        help="what the vehicles emulate: ardupilot (ArduCopter 4.5) or px4 (PX4 v1.15: its "
        "modes, OFFBOARD, parameters, mission protocol and failsafes)",
    )
    ap.add_argument(
        "--relay-fleet",
        action="store_true",
        help="every vehicle's port also answers for the rest of its process's fleet (one "
        "shared port for a ground station); by default each port answers only for its own "
        "vehicle, as ArduPilot and PX4 SITL instances do",
    )
    ap.add_argument("--gui", action="store_true", help="open the PyBullet GUI")
    ap.add_argument(
        "--processes",
        type=int,
        default=1,
        help="split the fleet over this many processes (one world each, consecutive "
        "system-id ranges, the same ports)",
    )
    ap.add_argument(
        "--backend",
        choices=["mavlink", "ardupilot-json"],
        default="mavlink",
        help="mavlink: our ArduCopter emulation; ardupilot-json: physics only, for ArduPilot "
        "SITL instances started with --model JSON (instance i on UDP json-port + 10 i)",
    )
    ap.add_argument(
        "--json-port", type=int, default=9002, help="UDP port of ArduPilot JSON instance 0"
    )
    ap.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop after this many seconds of sim time (default: until signalled)",
    )
    ap.add_argument(
        "--log-level",
        default="INFO",
        choices=["DEBUG", "INFO", "WARNING", "ERROR"],
        help="logging level",
    )
    return ap


def config_from_args(args: argparse.Namespace) -> FleetConfig:
    """Turn parsed arguments into a fleet configuration."""
    outputs = list(args.out) if args.out else list(DEFAULT_OUTPUTS)
    if args.no_gcs:
        outputs = [o for o in outputs if o[1] != 14550]
    return FleetConfig(
        vehicles=args.vehicles, model=args.model, speedup=args.speedup,
        sysid_start=args.sysid_start, bind_host=args.bind, base_port=args.base_port,
        outputs=outputs, home=args.home, spacing_m=args.spacing,
        physics_hz=args.physics_hz, control_hz=args.control_hz,
        variant=PhysicsVariant(args.physics), gui=args.gui, relay=args.relay_fleet,
        autopilot=args.autopilot,
    )  # fmt: skip


def main(argv: list[str] | None = None, prog: str = "python -m sitl") -> int:
    """Run a fleet until signalled or for --duration; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(prog).parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    if args.processes != 1:
        from sitl import multiprocess

        try:
            if args.backend != "mavlink":
                raise ValueError(f"--processes splits the mavlink backend only, not {args.backend}")
            config_from_args(args).validate()
            multiprocess.split(args.vehicles, args.sysid_start, args.processes)
        except (FleetError, ValueError) as exc:
            print(f"sitl: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        return multiprocess.run(argv, args.vehicles, args.sysid_start, args.processes)
    fleets: list[Fleet] = []
    stopping = threading.Event()
    received: list[int] = []

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        logger.info("signal %d: shutting down", signum)
        if not received:
            received.append(signum)
        stopping.set()
        for fleet in fleets:
            fleet.stop()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        # Installed before the fleet is built, so a signal during start-up also ends cleanly.
        previous = {s: signal.signal(s, _on_signal) for s in STOP_SIGNALS}
    if args.backend == "ardupilot-json":
        code = _serve_ardupilot_json(args, stopping, previous)
        return SIGNAL_EXIT_BASE + received[0] if received and code == 0 else code
    try:
        try:
            fleet = Fleet(config_from_args(args))
        except (FleetError, ValueError) as exc:
            print(f"sitl: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        fleets.append(fleet)
        if str(args.data_dir) not in ("", ".") and args.autopilot == "ardupilot":
            for vehicle in fleet.vehicles:
                vehicle.params.attach(args.data_dir)
        if args.signing_key is not None:
            for link in fleet.links:
                signing.enable(link.endpoint.mav, args.signing_key)
        try:
            if not stopping.is_set():
                fleet.run(args.duration)
        finally:
            fleet.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    logger.info("stopped at sim time %.1f s", fleet.clock.time_s)
    return SIGNAL_EXIT_BASE + received[0] if received else 0


def _serve_ardupilot_json(
    args: argparse.Namespace, stopping: threading.Event, previous: dict
) -> int:  # fmt: skip
    from sitl.ardupilot_json import serve_fleet

    try:
        try:
            sim_s = serve_fleet(
                args.vehicles, args.sysid_start, MODELS[args.model], args.spacing, args.bind,
                args.json_port, stopping.is_set, args.duration,
            )  # fmt: skip
        except OSError as exc:
            print(f"sitl: error: cannot bind udp {args.bind}:{args.json_port}: "
                  f"{exc.strerror or exc}", file=sys.stderr)  # fmt: skip
            return EXIT_USAGE
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    logger.info("stopped at physics time %.1f s", sim_s)
    return 0
