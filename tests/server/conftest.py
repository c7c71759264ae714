"""Fixtures: a fresh app per test on free ports, and loopback fake vehicles."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from tests.server.fake_vehicle import FakeVehicle


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def settings(tmp_path: Path) -> Settings:
    return Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"],
        data_dir=tmp_path,
        # The server's default: at 2 s, a fake vehicle's thread starved on a busy machine
        # while the planning pool started was taken for lost before it took off.
        vehicle_timeout_s=5.0,
        command_timeout_s=0.5,
    )


@contextmanager
def open_client(settings: Settings, **kwargs: Any) -> Iterator[TestClient]:
    """The app of ``settings`` in a TestClient that sends its API token (required by default)."""
    with TestClient(create_app(settings), **kwargs) as c:
        token = c.app.state.token  # type: ignore[attr-defined]
        if token is not None:
            c.headers["Authorization"] = f"Bearer {token}"
        yield c


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    with open_client(settings) as c:
        yield c


@pytest.fixture
def fleet(settings: Settings) -> Iterator[Callable[[int], list[FakeVehicle]]]:
    started: list[FakeVehicle] = []
    port = int(settings.mavlink[0].rsplit(":", 1)[1])

    def start(n: int) -> list[FakeVehicle]:
        for k in range(1, n + 1):
            v = FakeVehicle(k, ("127.0.0.1", port), (5.0 * (k - 1), 0.0, 0.0))
            v.start()
            started.append(v)
        return started

    yield start
    for v in started:
        v.stop()


def wait_until(check: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if check():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
