"""`swarmlink serve` and `swarmlink sitl` alone stop on SIGINT and SIGHUP, even with SIGINT
inherited ignored (as a background job of a non-interactive shell gets it)."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.e2e.conftest import free_port, free_port_block


def _ignoring_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _start(cmd: list[str], log: Path) -> subprocess.Popen[bytes]:
    with log.open("w") as out:
        return subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.STDOUT, preexec_fn=_ignoring_sigint
        )


def _wait_for_line(proc: subprocess.Popen[bytes], log: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text()
        if text in log.read_text(errors="replace"):
            return
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} in {timeout_s} s:\n{log.read_text()}")


def _stop(proc: subprocess.Popen[bytes], sig: signal.Signals, timeout_s: float = 30) -> int:
    proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGHUP], ids=lambda s: s.name)
def test_sitl_stops_cleanly(tmp_path: Path, sig: signal.Signals) -> None:
    log = tmp_path / "sitl.log"
    cmd = [sys.executable, "-m", "sitl", "-n", "1", "--base-port", str(free_port_block(1)),
           "--out", f"127.0.0.1:{free_port()}", "--no-gcs"]  # fmt: skip
    proc = _start(cmd, log)
    _wait_for_line(proc, log, "vehicles up", 60)
    assert _stop(proc, sig) == 128 + sig, log.read_text()  # as --processes K and serve do
    assert f"signal {int(sig)}: shutting down" in log.read_text()


@pytest.mark.slow
def test_serve_stops_on_sigint_inherited_ignored(tmp_path: Path) -> None:
    port = free_port(socket.SOCK_STREAM)
    log = tmp_path / "server.log"
    cmd = [sys.executable, "-m", "server", "serve", "--port", str(port),
           "--mavlink", f"udpin:127.0.0.1:{free_port()}", "--data-dir", str(tmp_path)]  # fmt: skip
    proc = _start(cmd, log)
    _wait_for_line(proc, log, "Application startup complete", 90)
    assert httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=5).status_code == 200
    assert _stop(proc, signal.SIGINT) == 128 + signal.SIGINT, log.read_text()
    assert "SIGINT: shutting down" in log.read_text()
