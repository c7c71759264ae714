"""Two missions at once on a real SITL fleet: pause and resume one, abort the other, then
SIGKILL the server mid-flight and restart it on the same database.

What the vehicles did is read from an independent pymavlink listener on the
ground-station port, not from the server. The server runs with its ground-station
failsafe off (``SWARMLINK_GCS_FAILSAFE=false``), so the killed server leaves its
vehicles in the air, and the abort after the restart is what lands them.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.conftest import Stack

LONG_HOLD = 300.0
"""Hold per waypoint [s of vehicle time]: nothing ends before the test is done with it."""


def _mission(vehicles: list[int], y: float) -> dict[str, Any]:
    return {"name": f"hold-{y:g}", "hold_s": LONG_HOLD, "takeoff_alt_m": 8.0,
            "vehicles": [{"id": k} for k in vehicles],
            "waypoints": [[5.0 * (k - 1), y, 8.0] for k in (vehicles or [3, 4])]}  # fmt: skip


def _until(check: Callable[[], bool], timeout_s: float, what: str, stack: Stack) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if check():
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}\n{stack.logs()}")


def _phases(client: httpx.Client, mission_id: int) -> set[str]:
    view = client.get(f"/missions/{mission_id}").json()
    return {v["phase"] for v in view["progress"]["vehicles"].values()}


def _mode(stack: Stack, k: int) -> tuple[bool, int] | None:
    states = stack.gcs.states.get(k)
    return states[-1] if states else None


@pytest.fixture
def no_gcs_failsafe(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The server processes started after this inherit the setting (failsafe off).

    They also start in ``tmp_path``: the SITL keeps the parameters set on its vehicles
    under ./data/sitl, and a run whose fleet stopped before its server could restore them
    would leave a failsafe armed there.
    """
    monkeypatch.setenv("SWARMLINK_GCS_FAILSAFE", "false")
    monkeypatch.chdir(tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("stack", [(4, 10.0)], indirect=True)
def test_two_missions_pause_resume_abort_and_a_server_killed_mid_flight(
    no_gcs_failsafe: None, stack: Stack
) -> None:
    with stack.client(30) as client:
        stack.wait_ready(client)
        first = client.post("/missions", json=_mission([1, 2], 15.0))
        assert first.status_code == 201, first.text
        clash = client.post("/missions", json=_mission([2, 3], 25.0))
        assert clash.status_code == 409 and "vehicle 2 is flying mission" in clash.text
        second = client.post("/missions", json=_mission([], 25.0))
        assert second.status_code == 201, second.text
        a, b = first.json()["id"], second.json()["id"]
        assert sorted(r["vehicle_id"] for r in second.json()["plan"]["routes"]) == [3, 4]
        _until(lambda: _phases(client, a) == _phases(client, b) == {"flying"}, 120,
               "both missions in the air", stack)  # fmt: skip

        assert client.post(f"/missions/{a}/pause").status_code == 200
        _until(lambda: all(_mode(stack, k) == (True, mavlink2.COPTER_MODE_LOITER) for k in (1, 2)),
               30, "mission A's vehicles in LOITER", stack)  # fmt: skip
        assert _mode(stack, 3) == (True, mavlink2.COPTER_MODE_GUIDED)  # B flies on
        assert client.post(f"/missions/{a}/pause").status_code == 409
        assert client.post(f"/missions/{a}/resume").status_code == 200
        _until(lambda: all(_mode(stack, k) == (True, mavlink2.COPTER_MODE_GUIDED) for k in (1, 2)),
               30, "mission A's vehicles back in GUIDED", stack)  # fmt: skip

        assert client.post(f"/missions/{b}/abort").status_code == 200
        _until(lambda: client.get(f"/missions/{b}").json()["status"] == "aborted", 120,
               "mission B aborted", stack)  # fmt: skip
        for k in (3, 4):
            armed, mode = _mode(stack, k) or (True, -1)
            assert not armed and mode == mavlink2.COPTER_MODE_LAND, (k, armed, mode)
            assert stack.gcs.altitude(k) < 0.5
        assert client.get(f"/missions/{a}").json()["status"] == "running"
        events_before = client.get(f"/missions/{a}/events").text.count("data: ")

    server = stack.procs[0]
    server.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    server.wait(timeout=10)
    restarted = _restart_server(stack)
    # Failsafe off: nothing makes them leave. 5 s wall is 50 s of their clock (>> the 30 s
    # the failsafe would have waited at this speed-up).
    _until(lambda: time.monotonic() - killed > 5.0, 10, "5 s after the kill", stack)
    for k in (1, 2):
        assert _mode(stack, k) == (True, mavlink2.COPTER_MODE_GUIDED), (k, _mode(stack, k))
        assert stack.gcs.altitude(k) > 2.0
    try:
        with stack.client(30) as client:
            _until(lambda: client.get("/health").status_code == 200, 120, "the restart", stack)
            view = client.get(f"/missions/{a}").json()
            assert view["status"] == "interrupted"
            events = client.get(f"/missions/{a}/events").text.count("data: ")
            assert events >= events_before - 1  # snapshots and events were written as they came
            assert client.get(f"/missions/{b}").json()["status"] == "aborted"
            _until(lambda: _heard(client, {1, 2}), 60, "vehicles 1 and 2 heard again", stack)
            reply = client.post(f"/missions/{a}/abort")
            assert reply.status_code == 200 and reply.json()["status"] == "aborted"
            _until(lambda: all(not (_mode(stack, k) or (True, 0))[0] for k in (1, 2)), 120,
                   "mission A's vehicles landed after the abort", stack)  # fmt: skip
    finally:
        restarted.terminate()
        restarted.wait(timeout=30)


def _heard(client: httpx.Client, ids: set[int]) -> bool:
    fleet = client.get("/vehicles").json()
    return ids <= {v["id"] for v in fleet if v["connected"] and v["armed"]}


def _restart_server(stack: Stack) -> subprocess.Popen[bytes]:
    """The server again, same ports and data directory (what a supervisor would do)."""
    log = (stack.tmp / "server-restarted.log").open("w")
    cmd = [sys.executable, "-m", "server", "serve", "--port", str(stack.http_port), "--mavlink",
           f"udpin:127.0.0.1:{stack.mavlink_port}", "--data-dir", str(stack.tmp)]  # fmt: skip
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)

