"""SIGTERM stops ``swarmlink serve`` within seconds while a long plan is running."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.server.conftest import free_udp_port, wait_until
from tests.server.test_plans_api import _with_positions

STOP_BOUND_S = 20.0
"""Generous bound on the stop (the plan alone would run for minutes) [s]."""


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_sigterm_stops_the_server_while_it_plans(tmp_path: Path) -> None:
    port = _free_tcp_port()
    log = tmp_path / "serve.log"
    env = {**os.environ, "SWARMLINK_PLAN_TIME_LIMIT_S": "300"}
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "server", "serve", "--port", str(port), "--data-dir",
             str(tmp_path), "--mavlink", f"udpin:127.0.0.1:{free_udp_port()}"],
            stdout=out, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    base = f"http://127.0.0.1:{port}/api/v1"
    answers: list[object] = []

    def plan() -> None:
        try:
            answers.append(
                httpx.post(f"{base}/plans", params={"method": "lns", "time_limit_s": 300},
                           json=_with_positions("heterogeneous_5x5.json"), timeout=120)
            )  # fmt: skip
        except httpx.HTTPError as exc:
            answers.append(exc)

    try:
        wait_until(lambda: _healthy(base), 120, "the server and its planning workers")
        client = threading.Thread(target=plan, daemon=True)
        client.start()
        wait_until(lambda: "planning with lns" in log.read_text(), 30, "the plan to start")
        sent = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=STOP_BOUND_S + 10)
        stopped_s = time.monotonic() - sent
        client.join(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert stopped_s < STOP_BOUND_S, log.read_text()[-2000:]
    assert proc.returncode == 128 + signal.SIGTERM, log.read_text()[-2000:]
    (answer,) = answers
    assert not isinstance(answer, httpx.Response) or answer.status_code == 503, answer


def _healthy(base: str) -> bool:
    """Serving, with the planning workers started (before that a plan runs in a thread)."""
    try:
        return httpx.get(f"{base}/health", timeout=2).json().get("planner") == "ready"
    except (httpx.HTTPError, ValueError):
        return False
