"""``swarmlink up``: a local SITL fleet and the server as separate processes, one mission flown.

Both children talk real UDP MAVLink on loopback; this process talks to the
server over HTTP only, like any client. Children are stopped on success, on
failure and on SIGINT, SIGTERM or SIGHUP, whatever disposition this process
inherited (a background job of a non-interactive shell starts with SIGINT
ignored): the server first, whose shutdown lands every airborne vehicle and
arms none, then the fleet. The children run in their own process group, so a
Ctrl-C at the terminal reaches only this process, which stops them in that order.

Run again on the data directory of a run whose server crashed (``--data-dir``),
it finds the interrupted mission, says what its vehicles are doing, and by
default stops there: ``--resume`` flies the rest of it, ``--abort-interrupted``
lands its vehicles and flies the mission given.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from functools import partial
from pathlib import Path
from types import FrameType
from typing import Any

import httpx
from tqdm import tqdm

import missions
from missions.model import Mission
from policies import CONTROLLER_HELP, CONTROLLERS
from policies.base import NEAR_MISS_M

log = logging.getLogger(__name__)
EXAMPLES = Path(missions.__file__).resolve().parent / "examples"
DEFAULT_MISSION = EXAMPLES / "waypoints_6x20.json"
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
SERVER_STOP_S = 40.0
"""How long the server may take to land the fleet and exit before it is killed [s]."""
SITL_STOP_S = 10.0
"""How long the fleet may take to exit before it is killed [s]."""


class Stopped(BaseException):
    """A stop signal arrived; ``signum`` says which.

    A BaseException, as KeyboardInterrupt is, so that no library's ``except Exception``
    (tqdm's, around starting its monitor thread) swallows it.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class SignalGuard:
    """Turns SIGINT, SIGTERM and SIGHUP into :class:`Stopped`, raised at a safe point.

    Handlers are installed whatever disposition was inherited (``signal.signal``
    overrides ``SIG_IGN``). Inside :meth:`deferred` a signal is only recorded and
    raised when the block ends, so a child is never started without being
    registered for stopping. Only the first signal raises: the shutdown that
    follows it is not interrupted again.
    """

    def __init__(self) -> None:
        self.received: int | None = None
        self._depth = 0
        self._previous: dict[int, Any] = {}

    def install(self) -> None:
        self._previous = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.received is not None:
            return
        self.received = signum
        if self._depth == 0:
            raise Stopped(signum)

    @contextmanager
    def deferred(self) -> Iterator[None]:
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if self._depth == 0 and self.received is not None:
            raise Stopped(self.received)

    def shield(self) -> None:
        """From now on only record signals (the shutdown path)."""
        self._depth += 1

    def exit_code(self, code: int) -> int:
        """``code``, or 128 + the signal number once a stop signal arrived."""
        return code if self.received is None else 128 + self.received


def add_up(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "up",
        help="start a local SITL fleet and the server, fly a mission, print results",
        description="Start N simulated vehicles and the mission server as separate processes, "
        "submit a mission over HTTP, follow it with a progress bar and print a "
        "results table. Exit status 0 when every task was completed. On the data directory "
        "of a run whose server crashed, it reports the interrupted mission and what its "
        "vehicles are doing, and flies nothing unless told: --resume finishes that mission "
        "(tasks done before the crash are not flown again), --abort-interrupted lands its "
        "vehicles and flies --mission; with neither it exits with status 3.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--mission", type=Path, default=DEFAULT_MISSION, help="mission JSON file")
    p.add_argument(
        "-n",
        "--vehicles",
        type=int,
        default=None,
        help="vehicles to simulate (default: as many as the mission names)",
    )
    p.add_argument("--speedup", type=float, default=5.0, help="simulation speed-up over real time")
    p.add_argument("--method", default="hungarian", help="allocator (see `swarmlink allocators`)")
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=CONTROLLERS[0],
        help=f"setpoint controller: {CONTROLLER_HELP}",
    )
    p.add_argument("--seed", type=int, default=0, help="allocator seed")
    p.add_argument("--model", choices=("quad", "nano"), default="quad", help="vehicle model")
    p.add_argument("--http-port", type=int, default=8765, help="server HTTP port")
    p.add_argument("--mavlink-port", type=int, default=14540, help="server MAVLink UDP port")
    p.add_argument(
        "--gcs-port",
        type=int,
        default=14550,
        help="UDP port on 127.0.0.1 where the server's ground-station router sends the whole "
        "fleet and itself (QGroundControl listens there; MAVProxy: --master "
        "udpin:127.0.0.1:PORT); the vehicles no longer send there directly; 0: no router",
    )
    p.add_argument(
        "--signing-key",
        metavar="KEY",
        help="MAVLink 2 signing between the server and the vehicles (64 hex digits or a "
        "passphrase); a ground station on --gcs-port then needs the key too",
    )
    p.add_argument("--base-port", type=int, default=14580, help="vehicle k binds UDP base-port + k")
    p.add_argument(
        "--data-dir",
        type=Path,
        default=None,
        help="server data directory (default: a fresh temporary one)",
    )
    p.add_argument("--timeout", type=float, default=600.0, help="give up after this wall time [s]")
    p.add_argument(
        "--no-gcs-failsafe",
        dest="gcs_failsafe",
        action="store_false",
        help="do not arm the vehicles' ground-station failsafe (by default each vehicle "
        "returns and lands by itself 3 s after the server's heartbeat stops)",
    )
    p.add_argument(
        "--no-safety-filter",
        dest="safety_filter",
        action="store_false",
        help="fly the controller's set-points unfiltered (evaluation only; see `serve --help`)",
    )
    p.add_argument(
        "--allow-near-misses",
        action="store_true",
        help=f"exit 0 even when vehicles came closer than the near-miss distance (by default "
        f"a mission with near-miss incidents exits {NEAR_MISS_EXIT})",
    )
    after = p.add_mutually_exclusive_group()
    after.add_argument(
        "--resume",
        action="store_true",
        help="after a crash (same --data-dir): resume the interrupted mission instead of "
        "flying --mission",
    )
    after.add_argument(
        "--abort-interrupted",
        action="store_true",
        help="after a crash (same --data-dir): abort the interrupted mission (its airborne "
        "vehicles land), then fly --mission",
    )
    p.set_defaults(func=run_up)


def run_up(args: argparse.Namespace) -> int:
    """Fly one mission end to end; returns the process exit code."""
    try:
        mission = Mission.model_validate(json.loads(args.mission.read_text()))
    except (OSError, ValueError) as exc:
        print(f"error: cannot load mission {args.mission}: {exc}", file=sys.stderr)
        return 2
    n = args.vehicles or max(v.id for v in mission.vehicles)
    if n < max(v.id for v in mission.vehicles):
        print(
            f"error: mission names vehicle {max(v.id for v in mission.vehicles)} "
            f"but only {n} would be simulated",
            file=sys.stderr,
        )
        return 2
    data_dir = args.data_dir or Path("data") / "runs" / time.strftime("%Y%m%d-%H%M%S")
    data_dir.mkdir(parents=True, exist_ok=True)
    guard = SignalGuard()
    guard.install()
    try:
        return guard.exit_code(_run(args, mission, n, data_dir, guard))
    except Stopped:  # before the children were started, or while they were being started
        return guard.exit_code(1)
    finally:
        guard.restore()


def _run(
    args: argparse.Namespace, mission: Mission, n: int, data_dir: Path, guard: SignalGuard
) -> int:
    """Start the children, fly, and stop the children whatever happened."""
    with ExitStack() as stack:
        try:
            children = _start_children(stack, args, n, data_dir, guard)
            return _fly(args, mission, n, data_dir, children)
        except Stopped as stop:
            print(
                f"\ninterrupted by {signal.Signals(stop.signum).name}: landing the fleet, "
                "stopping the server and the SITL",
                file=sys.stderr,
            )
            return 1
        except RuntimeError as exc:
            print(f"error: {exc} (logs in {data_dir})", file=sys.stderr)
            return 1
        finally:
            guard.shield()  # before the stack closes: stopping the children is never cut short


Children = dict[str, "subprocess.Popen[bytes]"]


def _start_children(
    stack: ExitStack, args: argparse.Namespace, n: int, data_dir: Path, guard: SignalGuard
) -> Children:
    """Start the server and the SITL fleet, each logging to a file in ``data_dir``.

    They are stopped in that order when ``stack`` closes (the server lands the
    fleet on its way out, so the fleet must outlive it).
    """
    py = sys.executable
    sitl_cmd = [
        py,
        "-m",
        "sitl",
        "-n",
        str(n),
        "--speedup",
        str(args.speedup),
        "--model",
        args.model,
        "--base-port",
        str(args.base_port),
        "--out",
        f"127.0.0.1:{args.mavlink_port}",
        "--no-gcs",  # ground stations go through the server's router
    ]
    signing = ["--signing-key", args.signing_key] if args.signing_key else []
    router = ["--gcs-router", f"udpout:127.0.0.1:{args.gcs_port}"] if args.gcs_port else []
    server_cmd = [
        py,
        "-m",
        "server",
        "serve",
        "--port",
        str(args.http_port),
        "--mavlink",
        f"udpin:127.0.0.1:{args.mavlink_port}",
        "--data-dir",
        str(data_dir),
        "--controller",
        args.controller,
        "--near-miss",
        str(NEAR_MISS_M[args.model]),
        *([] if getattr(args, "gcs_failsafe", True) else ["--no-gcs-failsafe"]),
        *([] if getattr(args, "safety_filter", True) else ["--no-safety-filter"]),
        *router,
        *signing,
    ]
    sitl_cmd += signing
    children: Children = {}
    stack.callback(_stop_all, children)
    for name, cmd in (("server", server_cmd), ("sitl", sitl_cmd)):
        with guard.deferred():
            logfile = stack.enter_context((data_dir / f"{name}.log").open("w"))
            children[name] = subprocess.Popen(
                cmd,
                stdout=logfile,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                process_group=0,
            )
        log_path = data_dir / f"{name}.log"
        print(f"started {name} (pid {children[name].pid}), log {log_path}", file=sys.stderr)
    return children


def _check_children(children: Children, data_dir: Path) -> None:
    """Raise with the child's last log line if the server or the fleet has exited."""
    for name, proc in children.items():
        code = proc.poll()
        if code is not None:
            lines = (data_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
            raise RuntimeError(f"{name} exited with code {code}: {lines[-1] if lines else ''}")


def _stop_all(children: Children) -> None:
    """Stop the server (it lands the fleet), then the fleet; kill what outstays its bound."""
    for name, bound_s in (("server", SERVER_STOP_S), ("sitl", SITL_STOP_S)):
        if name in children:
            _stop(children[name], bound_s)


def _stop(proc: subprocess.Popen[bytes], bound_s: float) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=bound_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def _fly(
    args: argparse.Namespace, mission: Mission, n: int, data_dir: Path, children: Children
) -> int:
    base = f"http://127.0.0.1:{args.http_port}/api/v1"
    deadline = time.monotonic() + args.timeout
    alive = partial(_check_children, children, data_dir)
    with httpx.Client(base_url=base, timeout=10.0) as client:
        _wait_for(lambda: _ready(client), 120, "the server and its planner", alive)
        token = data_dir / "api_token"  # written by a server that requires a token
        page = f"http://127.0.0.1:{args.http_port}/"
        if token.exists():
            secret = token.read_text().strip()
            client.headers["Authorization"] = f"Bearer {secret}"
            page += f"#token={secret}"  # the page stores it and drops it from the address
        print(f"web view: {page}", file=sys.stderr)
        _wait_for(lambda: _connected(client) >= n, 60, f"{n} vehicles to connect", alive)
        interrupted = _interrupted(client, alive)
        if interrupted and not (args.resume or args.abort_interrupted):
            print(
                f"mission {interrupted[-1]} was interrupted by a crash of the server: rerun "
                "with --resume to finish it, or --abort-interrupted to land its vehicles and "
                "fly --mission",
                file=sys.stderr,
            )
            return INTERRUPTED_EXIT
        if args.resume and not interrupted:
            raise RuntimeError(f"--resume: no interrupted mission in {data_dir}")
        if args.resume:
            view = _resume(client, interrupted[-1], deadline, alive)
            print(format_results(view))
            return outcome(view, args.allow_near_misses)
        for mission_id in interrupted:
            status = client.post(f"/missions/{mission_id}/abort").json().get("status")
            print(f"mission {mission_id}: {status}", file=sys.stderr)
        if interrupted:
            _wait_for(lambda: not any(v["armed"] for v in client.get("/vehicles").json()), 120,
                      "the interrupted mission's vehicles to land", alive)  # fmt: skip
        reply = client.post(
            "/missions",
            params={"method": args.method, "seed": args.seed},
            json=mission.model_dump(mode="json", exclude_none=True),
            timeout=120.0,  # planning: the server's plan_time_limit_s, and a loaded machine
        )
        if reply.status_code != 201:
            raise RuntimeError(f"mission rejected ({reply.status_code}): {reply.text}")
        mission_id = reply.json()["id"]
        view = _follow(client, mission_id, deadline, alive)
    print(format_results(view))
    print(f"logs, database and telemetry log: {data_dir}", file=sys.stderr)
    return outcome(view, args.allow_near_misses)


INTERRUPTED_EXIT = 3
"""Exit status when an interrupted mission was found and neither --resume nor --abort-... given."""
NEAR_MISS_EXIT = 4
"""Exit status of a mission that completed with near-miss incidents (unless allowed)."""


def outcome(view: dict[str, Any], allow_near_misses: bool = False) -> int:
    """Exit status: 0 completed; 4 completed with near-misses (unless allowed); 1 otherwise."""
    if view["status"] != "completed":
        return 1
    near = (view.get("results") or {}).get("near_misses") or 0
    if near and not allow_near_misses:
        print(f"error: {near} near-miss incident(s): vehicles came closer than "
              f"{view['results'].get('near_miss_m')} m (--allow-near-misses to accept)",
              file=sys.stderr)
        return NEAR_MISS_EXIT
    return 0

FOUND_WAIT_S = 20.0
"""How long to wait for the server to report what an interrupted mission's vehicles do [s]."""


def _interrupted(client: httpx.Client, alive: Callable[[], None]) -> list[int]:
    """Interrupted missions (oldest first), each with what the server found, printed."""
    ids = sorted(m["id"] for m in client.get("/missions").json() if m["status"] == "interrupted")
    for mission_id in ids:
        found: list[str] = []

        def check(mission_id: int = mission_id, found: list[str] = found) -> bool:
            found[:] = [e["detail"] for e in _events(client, mission_id) if e["kind"] == "found"]
            return bool(found)

        _wait_for(check, FOUND_WAIT_S, f"the server's survey of mission {mission_id}", alive)
        print(f"found interrupted mission {mission_id}: {found[-1]}", file=sys.stderr)
    return ids


def _events(client: httpx.Client, mission_id: int) -> list[dict[str, Any]]:
    text = client.get(f"/missions/{mission_id}/events").text
    return [json.loads(x[6:]) for x in text.splitlines() if x.startswith("data: ")]


def _resume(
    client: httpx.Client, mission_id: int, deadline: float, alive: Callable[[], None]
) -> dict[str, Any]:
    reply = client.post(f"/missions/{mission_id}/resume")
    if reply.status_code != 200:
        raise RuntimeError(f"mission {mission_id} not resumed ({reply.status_code}): {reply.text}")
    print(f"resuming mission {mission_id}", file=sys.stderr)
    return _follow(client, mission_id, deadline, alive)


def _ready(client: httpx.Client) -> bool:
    reply = client.get("/health")
    return reply.status_code == 200 and reply.json().get("planner") == "ready"


def _connected(client: httpx.Client) -> int:
    vehicles = client.get("/vehicles").json()
    return sum(1 for v in vehicles if v["connected"] and v["position"] is not None)


def _wait_for(check: Any, timeout_s: float, what: str, alive: Callable[[], None]) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive()
        try:
            if check():
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"timed out after {timeout_s:.0f} s waiting for {what}")


def _follow(
    client: httpx.Client, mission_id: int, deadline: float, alive: Callable[[], None]
) -> dict[str, Any]:
    view = _mission_view(client, mission_id, alive)
    total = view["progress"]["tasks_total"]
    # On a terminal the bar redraws twice a second; in a log, every 10 s.
    every = 0.5 if sys.stderr.isatty() else 10.0
    with tqdm(
        total=total, desc=f"mission {mission_id}", unit="task", file=sys.stderr, mininterval=every
    ) as bar:
        while True:
            view = _mission_view(client, mission_id, alive)
            p = view["progress"]
            speedup = p["time_s"] / p["wall_s"] if p.get("wall_s") else 0.0
            bar.set_postfix_str(
                f"mission time {p['time_s']:.1f} s, speed-up x{speedup:.1f}, {view['status']}",
                refresh=False,
            )
            bar.update(p["tasks_done"] - bar.n)
            if view["status"] not in ("planned", "running", "paused"):
                bar.refresh()
                return view
            if time.monotonic() > deadline:
                raise RuntimeError(f"mission {mission_id} still {view['status']} at the time limit")
            time.sleep(0.5)


def _mission_view(
    client: httpx.Client, mission_id: int, alive: Callable[[], None], attempts: int = 10
) -> dict[str, Any]:
    """The mission as the server shows it.

    A request cut off (the server killed in the middle of answering) is retried
    for a few seconds, so that a server that has died is reported as exited
    (``alive`` raises) rather than as a connection error.
    """
    error: httpx.TransportError | None = None
    for _ in range(attempts):
        alive()
        try:
            return client.get(f"/missions/{mission_id}").json()  # type: ignore[no-any-return]
        except httpx.TransportError as exc:
            error = exc
            time.sleep(0.5)
    alive()
    raise RuntimeError(f"the server stopped answering: {error}")


def format_results(view: dict[str, Any]) -> str:
    """The results table printed at the end of ``swarmlink up``."""
    results = view.get("results") or {}
    rows = results.get("vehicles", [])
    lines = [
        f"mission {view['id']} ({view['name']}, {view['method']}): {view['status']}",
        f"{'vehicle':>7}  {'tasks':>7}  {'distance m':>10}  {'flight s':>8}  state",
    ]
    for r in rows:
        flight = f"{r['flight_time_s']:.1f}" if r["flight_time_s"] is not None else "-"
        lines.append(
            f"{r['vehicle_id']:>7}  {r['tasks_done']:>3}/{r['tasks_assigned']:<3}  "
            f"{r['distance_m']:>10.1f}  {flight:>8}  {r['phase']}"
        )
    total = sum(r["distance_m"] for r in rows)
    lines.append(
        f"{'all':>7}  {results.get('tasks_done', 0):>3}/{results.get('tasks_total', 0):<3}  "
        f"{total:>10.1f}  {results.get('mission_time_s', 0):>8.1f}  "
        f"(mission time {results.get('mission_time_s', 0):.1f} s, "
        f"wall {results.get('wall_time_s', 0):.1f} s)"
    )
    sep = results.get("min_separation_m")
    lines.append(
        f"controller {results.get('controller') or '-'}: minimum separation "
        + (f"{sep:.2f} m" if sep is not None else "-")
        + f", near-misses {results.get('near_misses', '-')} "
        f"(closer than {results.get('near_miss_m') or '-'} m)"
    )
    filt = results.get("safety_filter") or {}
    if filt.get("on"):
        lines.append(
            f"safety filter: on, changed set-points on {filt['ticks_changed']} of "
            f"{filt['ticks']} ticks ({filt['setpoints_changed']} set-points)"
        )
    elif filt:
        lines.append("safety filter: OFF (--no-safety-filter)")
    incidents = results.get("incidents") or []
    if incidents:
        lines.append(f"{'incident':>8}  {'time s':>7}  {'vehicles':>9}  {'closest m':>9}  phases")
        for k, inc in enumerate(incidents, 1):
            a, b = inc["vehicles"]
            lines.append(f"{k:>8}  {inc['time_s']:>7.1f}  {f'{a}-{b}':>9}  "
                         f"{inc['distance_m']:>9.2f}  {'/'.join(inc['phases'])}")
        if len(incidents) < (results.get("near_misses") or 0):
            lines.append(f"  ... and {results['near_misses'] - len(incidents)} more")
    return "\n".join(lines)
