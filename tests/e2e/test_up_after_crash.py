"""`swarmlink up` run again on the data directory of a run whose server was killed mid-flight.

The first run loses its server (SIGKILL) and stops; the second, with no choice
given, reports the interrupted mission and what its vehicles are doing and flies
nothing (exit 3); the third, with ``--resume``, finishes it, each task done once.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.e2e.conftest import free_port, free_port_block

MISSION = {
    "name": "short", "hold_s": 8.0, "takeoff_alt_m": 6.0,
    "vehicles": [{"id": 1}, {"id": 2}],
    "waypoints": [[x, y, 6.0] for y in (10.0, 20.0) for x in (-5.0, 10.0)],
}  # fmt: skip
RUN_S = 150.0
"""Bound on one `up` run [s, wall]."""


def _up(tmp: Path, http_port: int, *extra: str) -> subprocess.Popen[bytes]:
    (tmp / "mission.json").write_text(json.dumps(MISSION))
    cmd = [sys.executable, "-m", "server", "up", "--speedup", "10", "--http-port", str(http_port),
           "--mavlink-port", str(free_port()), "--gcs-port", str(free_port()),
           "--base-port", str(free_port_block(2)), "--data-dir", str(tmp / "run"),
           "--mission", str(tmp / "mission.json"), *extra]  # fmt: skip
    err = (tmp / f"up{len(list(tmp.glob('up*.err')))}.err").open("w")
    # cwd: the SITL keeps its vehicles' parameters under ./data/sitl
    return subprocess.Popen(cmd, stdout=err, stderr=subprocess.STDOUT, cwd=tmp)


def _done(base: str) -> int:
    try:
        return int(httpx.get(f"{base}/missions/1", timeout=2).json()["progress"]["tasks_done"])
    except (httpx.HTTPError, KeyError, ValueError):
        return 0


@pytest.mark.slow
def test_up_reports_the_interrupted_mission_then_resumes_it(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_STREAM)
    first = _up(tmp_path, port)
    try:
        deadline = time.monotonic() + RUN_S
        while _done(f"http://127.0.0.1:{port}/api/v1") < 1:
            assert first.poll() is None and time.monotonic() < deadline, (
                tmp_path / "up0.err"
            ).read_text()
            time.sleep(0.1)
        server_pid = int(
            re.findall(r"started server \(pid (\d+)\)", (tmp_path / "up0.err").read_text())[0]
        )
        os.kill(server_pid, signal.SIGKILL)
        assert first.wait(timeout=60) == 1
    finally:
        if first.poll() is None:
            first.kill()
    assert "server exited" in (tmp_path / "up0.err").read_text()

    second = _up(tmp_path, free_port(socket.SOCK_STREAM))
    assert second.wait(timeout=RUN_S) == 3
    out = (tmp_path / "up1.err").read_text()
    assert re.search(r"found interrupted mission 1: vehicle 1 disarmed \w+ at", out), out[-2000:]
    assert "--resume" in out and "--abort-interrupted" in out

    third = _up(tmp_path, free_port(socket.SOCK_STREAM), "--resume")
    assert third.wait(timeout=RUN_S) == 0, (tmp_path / "up2.err").read_text()[-3000:]
    out = (tmp_path / "up2.err").read_text()
    assert "resuming mission 1" in out and "mission 1 (short" in out, out[-2000:]
    with sqlite3.connect(tmp_path / "run" / "swarmlink.db") as db:
        done = [t for (t,) in db.execute("select task_id from events where kind = 'done'")]
        (count,) = db.execute("select count(*) from missions").fetchone()
    assert count == 1, "no new mission was flown"
    assert sorted(done) == sorted({f"wp{k}/0" for k in range(1, 5)}), done
