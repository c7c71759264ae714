"""Real processes for end-to-end tests: the SITL fleet, the server, a ground-station listener."""

from __future__ import annotations

import math
import os
import secrets
import socket
import subprocess
import sys
import threading
import time
from collections import defaultdict, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from sitl.bench import free_base_port  # noqa: E402


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


free_port_block = free_base_port
"""A base port such that base+1 .. base+count are free UDP ports (the SITL's own finder)."""


class GroundStation(threading.Thread):
    """A pymavlink listener on the ground-station port, as QGroundControl listens on 14550.

    Vehicles (or the server's ground-station router) send to it. With ``heartbeat``
    it also heartbeats, once a second, whoever it last heard from, as every ground
    station does: the router routes the fleet only to a ground station it hears.
    """

    def __init__(self, port: int, heartbeat: bool = False) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", dialect="ardupilotmega", source_system=255,
            source_component=mavutil.mavlink.MAV_COMP_ID_MISSIONPLANNER,
        )  # fmt: skip
        self.heartbeat = heartbeat
        self.heartbeats: set[int] = set()
        self.components: set[tuple[int, int]] = set()
        """(system, component) of every heartbeat heard."""
        self.positions: dict[int, list[tuple[float, float, float]]] = defaultdict(list)
        self.states: dict[int, list[tuple[bool, int]]] = defaultdict(list)
        """Per system id, each heartbeat's (armed, ArduCopter custom mode)."""
        self.replies: deque[Any] = deque(maxlen=2000)
        """The latest COMMAND_ACK and PARAM_VALUE messages heard."""
        self._halt = threading.Event()
        self._send_lock = threading.Lock()

    def send(self, msg: Any) -> None:
        """Send one message (from any thread) to whoever was last heard from."""
        with self._send_lock:
            self.conn.mav.send(msg)

    def run(self) -> None:
        next_beat = 0.0
        while not self._halt.is_set():
            if self.heartbeat and time.monotonic() >= next_beat:
                next_beat = time.monotonic() + 1.0
                self.send(self.conn.mav.heartbeat_encode(
                    mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavutil.mavlink.MAV_STATE_ACTIVE,
                ))  # fmt: skip
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() in ("COMMAND_ACK", "PARAM_VALUE"):
                self.replies.append(msg)
            elif msg.get_type() == "HEARTBEAT":
                self.components.add((msg.get_srcSystem(), msg.get_srcComponent()))
                self.heartbeats.add(msg.get_srcSystem())
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.states[msg.get_srcSystem()].append((armed, msg.custom_mode))
            elif msg.get_type() == "LOCAL_POSITION_NED":
                self.positions[msg.get_srcSystem()].append((msg.y, msg.x, -msg.z))

    def altitude(self, sysid: int) -> float:
        """Latest reported altitude [m above home], -inf before any position."""
        track = self.positions.get(sysid)
        return track[-1][2] if track else -math.inf

    def closest(self, sysid: int, point: tuple[float, float, float]) -> float:
        return min((math.dist(p, point) for p in self.positions[sysid]), default=math.inf)

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=2)
        self.conn.close()


class Stack:
    """SITL + server processes on free loopback ports.

    The server requires its API token (the default): the harness writes one into the
    data directory, owner-only, before the server starts (the server reads a stored
    token), and :meth:`client` sends it. The vehicles keep their parameters in the
    data directory too, so a test never starts with what another left on them (say, a
    ground-station failsafe a killed server armed). With ``router`` the ground station
    is served by the server's ground-station router (the vehicles do not send to it
    directly); ``signing_key`` / ``server_key`` give the SITL's and the server's keys.
    """

    def __init__(
        self,
        tmp: Path,
        vehicles: int,
        speedup: float,
        router: bool = False,
        signing_key: str | None = None,
        server_key: str | None = None,
    ) -> None:
        self.tmp = tmp
        self.http_port = free_port(socket.SOCK_STREAM)
        self.mavlink_port = free_port()
        self.gcs = GroundStation(free_port(), heartbeat=router)
        self.base_port = free_port_block(vehicles)
        self.procs: list[subprocess.Popen[bytes]] = []
        self.vehicles = vehicles
        self.speedup = speedup
        self.router = router
        self.signing_key = signing_key
        self.server_key = server_key
        self.base = f"http://127.0.0.1:{self.http_port}/api/v1"
        self.token = _stored_token(tmp)
        self.headers = {"Authorization": f"Bearer {self.token}"}

    def client(self, timeout: float = 10.0) -> httpx.Client:
        """An HTTP client of the server's API that sends the token."""
        return httpx.Client(base_url=self.base, headers=self.headers, timeout=timeout)

    def server_command(self) -> list[str]:
        cmd = [sys.executable, "-m", "server", "serve", "--port", str(self.http_port), "--mavlink",
               f"udpin:127.0.0.1:{self.mavlink_port}", "--data-dir", str(self.tmp)]  # fmt: skip
        if self.router:
            cmd += ["--gcs-router", f"udpout:127.0.0.1:{self.gcs_port}"]
        if self.server_key:
            cmd += ["--signing-key", self.server_key]
        return cmd

    @property
    def gcs_port(self) -> int:
        return int(self.gcs.conn.port.getsockname()[1])

    def start(self) -> None:
        self.gcs.start()
        self._spawn("server", self.server_command())
        sitl = [sys.executable, "-m", "sitl", "-n", str(self.vehicles), "--speedup",
                str(self.speedup), "--base-port", str(self.base_port),
                "--out", f"127.0.0.1:{self.mavlink_port}",
                "--data-dir", str(self.tmp / "sitl")]  # fmt: skip
        sitl += ["--no-gcs"] if self.router else ["--out", f"127.0.0.1:{self.gcs_port}"]
        if self.signing_key:
            sitl += ["--signing-key", self.signing_key]
        self._spawn("sitl", sitl)

    def _spawn(self, name: str, cmd: list[str]) -> None:
        log = (self.tmp / f"{name}.log").open("w")
        self.procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT))

    def wait_ready(self, client: httpx.Client, timeout_s: float = 60) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for proc in self.procs:
                assert proc.poll() is None, f"a child exited early: {self.logs()}"
            try:
                vehicles = client.get("/vehicles").json()
                if (
                    sum(v["connected"] and v["position"] is not None for v in vehicles)
                    >= self.vehicles
                ):
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"fleet not ready in {timeout_s} s: {self.logs()}")

    def logs(self) -> str:
        return "\n".join(p.read_text()[-3000:] for p in sorted(self.tmp.glob("*.log")))

    def stop(self) -> None:
        for proc in self.procs:
            proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.gcs.stop()


def _stored_token(data_dir: Path) -> str:
    """The API token in ``data_dir/api_token``, written owner-only first if there is none."""
    path = data_dir / "api_token"
    if not path.exists():
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_urlsafe(32) + "\n")
    return path.read_text().strip()


@contextmanager
def running(stack: Stack) -> Iterator[Stack]:
    """``stack`` started, and stopped whatever happens."""
    stack.start()
    try:
        yield stack
    finally:
        stack.stop()


def until(check: Callable[[], Any], timeout_s: float, what: str, stack: Stack) -> Any:
    """Poll ``check`` (an HTTP error counts as not yet) until it returns something true."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if found := check():
                return found
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}\n{stack.logs()}")


@pytest.fixture
def stack(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Stack]:
    vehicles, speedup = getattr(request, "param", (6, 10.0))
    with running(Stack(tmp_path, vehicles, speedup)) as s:
        yield s
