"""`swarmlink up`, the README's first command, as a user runs it, and stopped by signals.

Each stop test waits for its moment by a condition (the children's pids on
stderr, the HTTP API, the ground-station port) and flies a mission that holds
for minutes of vehicle time, so nothing ends before the signal. What the
vehicles did is read from a pymavlink ground station on up's ground-station
port, which the server's router feeds (the server lands the fleet before it
exits, so the landing is heard there).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.conftest import GroundStation, free_port, free_port_block

HOLDING = {
    "name": "holding",
    "hold_s": 600.0,
    "takeoff_alt_m": 10.0,
    "vehicles": [
        {"id": k, "capabilities": {"visit": 1.0}, "cruise_speed_mps": 5.0,
         "max_range_m": 2000.0, "position": [5.0 * (k - 1), 0.0, 0.0]}
        for k in (1, 2)
    ],
    "waypoints": [[10.0, 15.0, 10.0], [-10.0, 15.0, 10.0]],
}  # fmt: skip
"""Two vehicles, each to hold ten minutes of vehicle time over a waypoint."""
FLEET = (1, 2)
STOP_WAIT_S = 90.0
"""Bound on how long `up` may take to land the fleet and stop its children [s]."""


def _up_command(
    tmp_path: Path, gcs_port: int | None = None, vehicles: int = 6, http_port: int | None = None
) -> list[str]:
    return [sys.executable, "-m", "server", "up", "--speedup", "10",
            "--http-port", str(http_port or free_port(socket.SOCK_STREAM)),
            "--mavlink-port", str(free_port()), "--gcs-port", str(gcs_port or free_port()),
            "--base-port", str(free_port_block(vehicles)), "--data-dir", str(tmp_path)]  # fmt: skip


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def _wait_until(check: Callable[[], bool], timeout_s: float, what: str, run: UpRun) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert run.proc.poll() is None, f"up exited ({run.proc.returncode}) before {what}"
        if check():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}\n{run.stderr()}")


@dataclass
class UpRun:
    """One `swarmlink up` process flying HOLDING, with a listener on its ground-station port."""

    proc: subprocess.Popen[bytes]
    gcs: GroundStation
    tmp: Path
    base: str

    def stderr(self) -> str:
        return (self.tmp / "up.err").read_text(errors="replace")

    def pids(self) -> list[int]:
        return [int(p) for p in re.findall(r"pid (\d+)", self.stderr())]

    def missions(self) -> list[dict[str, object]]:
        try:
            return list(httpx.get(f"{self.base}/missions", timeout=2).json())
        except httpx.HTTPError:
            return []

    def connected(self) -> int:
        try:
            fleet = httpx.get(f"{self.base}/vehicles", timeout=2).json()
        except httpx.HTTPError:
            return 0
        return sum(1 for v in fleet if v["connected"] and v["position"] is not None)

    def ever_armed(self) -> set[int]:
        return {k for k, states in self.gcs.states.items() if any(a for a, _ in states)}


def _launch(tmp_path: Path, method: str = "hungarian", background: bool = False) -> UpRun:
    mission = tmp_path / "holding.json"
    mission.write_text(json.dumps(HOLDING))
    gcs = GroundStation(free_port(), heartbeat=True)  # the router routes to a GCS it hears
    gcs.start()
    http_port = free_port(socket.SOCK_STREAM)
    cmd = _up_command(tmp_path, gcs.conn.port.getsockname()[1], len(FLEET), http_port)
    cmd += ["--mission", str(mission), "--method", method]
    if background:  # as a scheduler or CI runner starts it: a job of a non-interactive shell
        cmd = ["bash", "-c", 'pidfile=$1; shift; "$@" & echo $! > "$pidfile"; wait $!', "_",
               str(tmp_path / "up.pid"), *cmd]  # fmt: skip
    with (tmp_path / "up.out").open("w") as out, (tmp_path / "up.err").open("w") as err:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL)
    return UpRun(proc, gcs, tmp_path, f"http://127.0.0.1:{http_port}/api/v1")


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Callable[..., UpRun]]:
    runs: list[UpRun] = []

    def start(**kwargs: object) -> UpRun:
        runs.append(_launch(tmp_path, **kwargs))  # type: ignore[arg-type]
        return runs[-1]

    yield start
    for run in runs:
        if run.proc.poll() is None:
            run.proc.kill()
            run.proc.wait()
        for pid in run.pids():
            if _alive(pid):
                os.killpg(pid, signal.SIGKILL)
        run.gcs.stop()


def _moment(run: UpRun, moment: str) -> None:
    """Return once ``run`` is at ``moment``."""
    if moment == "startup":  # both children started; the server is not up yet
        _wait_until(lambda: len(run.pids()) == 2, 60, "both children to start", run)
    elif moment == "planning":  # every vehicle connected: up submits now; lns plans >= 1.5 s
        _wait_until(lambda: run.connected() == len(FLEET), 60, "the fleet to connect", run)
    elif moment == "submitted":
        _wait_until(lambda: bool(run.missions()), 90, "the mission to be accepted", run)
    elif moment == "flying":
        _wait_until(lambda: all(run.gcs.altitude(k) > 5.0 for k in FLEET), 120,
                    "every vehicle to climb above 5 m", run)  # fmt: skip
    else:
        raise ValueError(moment)


def _assert_stopped_cleanly(run: UpRun, sig: signal.Signals, pid: int) -> None:
    """``up`` exited 128 + sig, left no child, and every vehicle it flew ended disarmed, down."""
    os.kill(pid, sig)
    try:
        run.proc.wait(timeout=STOP_WAIT_S)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"up still running {STOP_WAIT_S} s after {sig.name}") from None
    err = run.stderr()
    assert run.proc.returncode == 128 + sig, err[-3000:]
    assert f"interrupted by {sig.name}" in err
    pids = run.pids()
    assert len(pids) == 2 and not any(_alive(p) for p in pids), err[-3000:]
    for k in run.ever_armed():
        armed, mode = run.gcs.states[k][-1]
        assert not armed, f"vehicle {k} still armed at the end"
        assert mode == mavlink2.COPTER_MODE_LAND, f"vehicle {k} ended in mode {mode}"
        assert run.gcs.altitude(k) < 0.5, f"vehicle {k} ended {run.gcs.altitude(k):.1f} m up"


@pytest.mark.slow
def test_up_flies_the_default_mission_and_prints_the_table(tmp_path: Path) -> None:
    done = subprocess.run(_up_command(tmp_path), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "waypoints-6x20, hungarian): completed" in done.stdout
    rows = [line for line in done.stdout.splitlines() if re.match(r"\s+\d+\s+\d+/\d+", line)]
    assert len(rows) == 6 and all(row.rstrip().endswith("landed") for row in rows)
    assert re.search(r"all\s+20/20", done.stdout)
    pids = [int(p) for p in re.findall(r"pid (\d+)", done.stderr)]
    assert len(pids) == 2 and not any(_alive(p) for p in pids)
    assert list((tmp_path / "tlogs").glob("*.tlog"))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "moment"),
    [
        pytest.param(sig, moment, id=f"{sig.name}-{moment}")
        for sig, moment in [
            (signal.SIGINT, "startup"),
            (signal.SIGTERM, "startup"),
            (signal.SIGTERM, "planning"),
            (signal.SIGINT, "submitted"),
            (signal.SIGHUP, "submitted"),
            (signal.SIGTERM, "flying"),
        ]
    ],
)
def test_a_signal_lands_the_fleet_and_leaves_no_process_behind(
    launch: Callable[..., UpRun], sig: signal.Signals, moment: str
) -> None:
    run = launch(method="lns" if moment == "planning" else "hungarian")
    _moment(run, moment)
    if moment == "flying":
        assert run.ever_armed() == set(FLEET)
    _assert_stopped_cleanly(run, sig, run.proc.pid)
    if moment in ("startup", "planning"):
        assert run.ever_armed() == set(), "a vehicle was armed after the stop signal"


@pytest.mark.slow
def test_ctrl_c_reaches_up_started_as_a_background_job(launch: Callable[..., UpRun]) -> None:
    """A background job of a non-interactive shell starts with SIGINT ignored; up still stops.

    Mid-flight: SIGINT, like SIGTERM in the test above, lands a fleet that is in the air.
    """
    probe = subprocess.run(["bash", "-c", "grep SigIgn /proc/self/status & wait"],
                           capture_output=True, text=True, check=True)  # fmt: skip
    assert int(probe.stdout.split()[1], 16) & (1 << (signal.SIGINT - 1)), "launcher check"
    run = launch(background=True)
    _wait_until(lambda: (run.tmp / "up.pid").exists() and len(run.pids()) == 2, 60,
                "up to start its children", run)  # fmt: skip
    pid = int((run.tmp / "up.pid").read_text())
    _moment(run, "flying")
    assert run.ever_armed() == set(FLEET)
    _assert_stopped_cleanly(run, signal.SIGINT, pid)
