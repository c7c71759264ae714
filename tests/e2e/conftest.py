"""Real processes for end-to-end tests: the SITL fleet, the server, a ground-station listener."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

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
    """An independent pymavlink listener on the ground-station port."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="ardupilotmega")
        self.heartbeats: set[int] = set()
        self.positions: dict[int, list[tuple[float, float, float]]] = defaultdict(list)
        self.states: dict[int, list[tuple[bool, int]]] = defaultdict(list)
        """Per system id, each heartbeat's (armed, ArduCopter custom mode)."""
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT":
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
    """SITL + server processes on free loopback ports."""

    def __init__(self, tmp: Path, vehicles: int, speedup: float) -> None:
        self.tmp = tmp
        self.http_port = free_port(socket.SOCK_STREAM)
        self.mavlink_port = free_port()
        self.gcs = GroundStation(free_port())
        self.base_port = free_port_block(vehicles)
        self.procs: list[subprocess.Popen[bytes]] = []
        self.vehicles = vehicles
        self.speedup = speedup
        self.base = f"http://127.0.0.1:{self.http_port}/api/v1"

    def start(self) -> None:
        self.gcs.start()
        gcs_port = self.gcs.conn.port.getsockname()[1]
        self._spawn(
            "server",
            [
                sys.executable,
                "-m",
                "server",
                "serve",
                "--port",
                str(self.http_port),
                "--mavlink",
                f"udpin:127.0.0.1:{self.mavlink_port}",
                "--data-dir",
                str(self.tmp),
            ],
        )
        self._spawn(
            "sitl",
            [
                sys.executable,
                "-m",
                "sitl",
                "-n",
                str(self.vehicles),
                "--speedup",
                str(self.speedup),
                "--base-port",
                str(self.base_port),
                "--out",
                f"127.0.0.1:{self.mavlink_port}",
                "--out",
                f"127.0.0.1:{gcs_port}",
            ],
        )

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


@pytest.fixture
def stack(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Stack]:
    vehicles, speedup = getattr(request, "param", (6, 10.0))
    s = Stack(tmp_path, vehicles, speedup)
    s.start()
    try:
        yield s
    finally:
        s.stop()
