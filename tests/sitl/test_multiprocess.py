"""`--processes K`: one fleet over K real processes, stopped cleanly by any stop signal."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl.multiprocess import child_argv, split
from tests.sitl.mavlink_peer import MavlinkPeer
from tests.sitl.test_cli import free_base_port


def test_split_gives_consecutive_ranges() -> None:
    assert split(50, 1, 2) == [(1, 25), (26, 25)]
    assert split(7, 11, 3) == [(11, 3), (14, 2), (16, 2)]
    assert split(1, 1, 1) == [(1, 1)]
    with pytest.raises(ValueError, match="cannot be split"):
        split(2, 1, 3)
    argv = child_argv(["-n", "50", "--processes", "2"], 26, 25)
    assert argv[-6:] == ["--processes", "1", "--sysid-start", "26", "--vehicles", "25"]


def _children(pid: int) -> list[int]:
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(c) for c in text.split()]


def _gone(pid: int, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start(peer: MavlinkPeer, base: int, log: Path, vehicles: int = 3) -> subprocess.Popen[bytes]:
    argv = [sys.executable, "-m", "sitl", "-n", str(vehicles), "--processes", "2",
            "--base-port", str(base), "--out", f"127.0.0.1:{peer.port}", "--no-gcs",
            "--speedup", "2"]  # fmt: skip
    with log.open("w") as out:
        return subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                preexec_fn=_ignore_sigint)  # fmt: skip


def _wait_up(proc: subprocess.Popen[bytes], log: Path, text: str, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        if text in log.read_text():
            return
        time.sleep(0.05)
    raise AssertionError(f"no {text!r}:\n{log.read_text()}")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP],
                         ids=lambda s: s.name)  # fmt: skip
def test_two_processes_serve_one_fleet_and_stop_on_signal(
    tmp_path: Path, sig: signal.Signals
) -> None:
    peer = MavlinkPeer()
    log = tmp_path / "sitl.log"
    base = free_base_port(3)
    proc = _start(peer, base, log)
    try:
        _wait_up(proc, log, "3 vehicles up in 2 processes: sysids 1..3")
        children = _children(proc.pid)
        assert len(children) == 2
        if sig is signal.SIGTERM:
            # every system id heartbeats, and the second process's vehicle answers on its port
            for sysid in (1, 2, 3):
                peer.wait_for("HEARTBEAT", sysid, timeout_s=20.0)
            ack = peer.command(("127.0.0.1", base + 3), 3, 520)  # REQUEST_AUTOPILOT_CAPABILITIES
            assert ack == 0
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 128 + sig, log.read_text()
        assert all(_gone(c) for c in children), log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        peer.close()


def test_a_child_that_fails_stops_the_others(tmp_path: Path) -> None:
    peer = MavlinkPeer()
    log = tmp_path / "sitl.log"
    base = free_base_port(3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", base + 3))  # the second process cannot bind sysid 3
        proc = _start(peer, base, log)
        try:
            assert proc.wait(timeout=60) == 2, log.read_text()
            assert f"127.0.0.1:{base + 3}" in log.read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            peer.close()


@pytest.mark.parametrize(
    ("argv", "text"),
    [(["--processes", "0", "-n", "2"], "at least one process"),
     (["--processes", "3", "-n", "2"], "cannot be split"),
     (["--processes", "2", "-n", "2", "--backend", "ardupilot-json"], "mavlink backend only")],
)  # fmt: skip
def test_bad_splits_exit_2(argv: list[str], text: str, capsys: pytest.CaptureFixture[str]) -> None:
    from sitl.cli import main

    assert main([*argv, "--duration", "0.01"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sitl: error:") and text in err
