"""`swarmlink up`, the README's first command, as a user runs it."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.e2e.conftest import free_port, free_port_block


def _up_command(tmp_path: Path) -> list[str]:
    return [sys.executable, "-m", "server", "up", "--speedup", "10",
            "--http-port", str(free_port(socket.SOCK_STREAM)),
            "--mavlink-port", str(free_port()), "--gcs-port", str(free_port()),
            "--base-port", str(free_port_block(6)), "--data-dir", str(tmp_path)]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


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
def test_ctrl_c_leaves_no_process_behind(tmp_path: Path) -> None:
    proc = subprocess.Popen(_up_command(tmp_path), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    pids: list[int] = []
    deadline = time.monotonic() + 60
    while len(pids) < 2 and time.monotonic() < deadline:
        line = proc.stderr.readline()
        pids += [int(p) for p in re.findall(r"pid (\d+)", line)]
    time.sleep(3)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err
    assert len(pids) == 2 and not any(_alive(p) for p in pids)
