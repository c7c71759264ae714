"""A mission flown by the server on a mixed fleet: 3 ArduCopter and 3 PX4 vehicles in two SITL
processes (real processes, real UDP). The server picks each vehicle's autopilot adapter from
its heartbeat: GUIDED for ArduCopter; Hold, AUTO.TAKEOFF, then OFFBOARD for PX4, with PX4's
datalink-loss failsafe armed before flight. Every task is done, and done once."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from pymavlink import mavutil

from tests.e2e.conftest import Stack, running
from tests.e2e.test_waypoint_mission import _when_all_down, fly

ARDUPILOT, PX4 = (1, 2, 3), (4, 5, 6)


class MixedStack(Stack):
    """The server, ArduCopter vehicles 1-3 in one SITL process, PX4 vehicles 4-6 in another."""

    def start(self) -> None:
        self.gcs.start()
        self._spawn("server", self.server_command())
        for name, first, extra in (("sitl-ardupilot", 1, []),
                                   ("sitl-px4", 4, ["--autopilot", "px4"])):  # fmt: skip
            self._spawn(name, [sys.executable, "-m", "sitl", "-n", "3", "--sysid-start",
                               str(first), "--speedup", str(self.speedup), "--base-port",
                               str(self.base_port), "--out", f"127.0.0.1:{self.mavlink_port}",
                               "--out", f"127.0.0.1:{self.gcs_port}", "--data-dir",
                               str(self.tmp / "sitl"), *extra])  # fmt: skip


@pytest.fixture
def mixed(tmp_path: Path) -> Iterator[Stack]:
    with running(MixedStack(tmp_path, 6, 8.0)) as s:
        yield s


def _events(client: httpx.Client, mission_id: int) -> list[dict[str, Any]]:
    text = client.get(f"/missions/{mission_id}/events").text
    return [json.loads(x[6:]) for x in text.splitlines() if x.startswith("data: ")]


@pytest.mark.slow
def test_a_mixed_ardupilot_and_px4_fleet_flies_one_mission(mixed: Stack) -> None:
    waypoints = [[x, y, 8.0] for y in (15.0, 30.0) for x in (-10.0, 10.0, 30.0)]
    vehicles = [{"id": k} for k in (*ARDUPILOT, *PX4)]
    mission = {"name": "mixed", "hold_s": 1.0, "takeoff_alt_m": 8.0, "radius_m": 2.0,
               "vehicles": vehicles, "waypoints": waypoints}  # fmt: skip
    with mixed.client(10) as client:
        view = fly(mixed, client, mission)
        tasks = view["progress"]["tasks"]
        assert len(tasks) == len(waypoints) and all(t["status"] == "done" for t in tasks.values())
        events = _events(client, view["id"])
        done = Counter(e["task_id"] for e in events if e["kind"] == "done")
        assert done == Counter({t: 1 for t in tasks}), done  # every task done once
        doers = {e["vehicle_id"] for e in events if e["kind"] == "done"}
        assert doers & set(PX4) and doers & set(ARDUPILOT), doers  # both kinds did tasks
        failsafe = {e["vehicle_id"]: e["detail"] for e in events if e["kind"] == "failsafe_set"}
        for k in PX4:
            assert "NAV_DLL_ACT 0->2" in failsafe[k] and "COM_DL_LOSS_T" in failsafe[k]
        for k in ARDUPILOT:
            assert "SYSID_MYGCS" in failsafe[k] and "FS_GCS_ENABLE 0->1" in failsafe[k]
        assert not [e for e in events if e["kind"] in ("vehicle_taken", "vehicle_failed")]
        restored = {e["vehicle_id"] for e in events if e["kind"] == "failsafe_restored"}
        assert restored == set(ARDUPILOT) | set(PX4)
        fleet = {v["id"]: v for v in _when_all_down(client, 30)}
    assert {fleet[k]["autopilot"] for k in PX4} == {"px4"}
    assert {fleet[k]["autopilot"] for k in ARDUPILOT} == {"ardupilot"}
    assert all(not v["armed"] for v in fleet.values()), fleet
    assert {fleet[k]["native_mode"] for k in PX4} == {"LAND"}  # AUTO.LAND, shown as PX4 names it


def _px4_mode(stack: Stack, k: int) -> tuple[bool, str]:
    """(armed, PX4 mode name) of vehicle ``k``'s latest heartbeat at the ground station."""
    states = stack.gcs.states.get(k)
    if not states:
        return (False, "UNKNOWN")
    armed, custom = states[-1]
    return armed, str(mavutil.interpret_px4_mode(0, custom))


def _wait(check: Callable[[], bool], timeout_s: float, what: str, stack: Stack) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if check():
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}\n{stack.logs()}")


@pytest.mark.slow
def test_px4_vehicles_pause_resume_and_return_by_themselves_when_the_server_dies(
    mixed: Stack,
) -> None:
    """Pause holds PX4 vehicles in Hold, resume takes them back to OFFBOARD; killed, the
    server's set-points stop (COM_OF_LOSS_T: position mode) and then its heartbeat
    (NAV_DLL_ACT, armed by the server: RTL), and they land by themselves; restarted, the
    server finds the mission interrupted and aborts it."""
    mission = {"name": "px4-hold", "hold_s": 600.0, "takeoff_alt_m": 8.0,
               "vehicles": [{"id": k} for k in PX4],
               "waypoints": [[5.0 * (k - 1), 20.0, 8.0] for k in PX4]}  # fmt: skip
    with mixed.client(30) as client:
        mixed.wait_ready(client)
        reply = client.post("/missions", json=mission)
        assert reply.status_code == 201, reply.text
        mission_id = reply.json()["id"]

        def phases() -> set[str]:
            view = client.get(f"/missions/{mission_id}").json()
            return {v["phase"] for v in view["progress"]["vehicles"].values()}

        _wait(lambda: phases() == {"flying"}, 120, "the PX4 vehicles flying", mixed)
        _wait(lambda: all(_px4_mode(mixed, k) == (True, "OFFBOARD") for k in PX4), 30,
              "OFFBOARD", mixed)  # fmt: skip
        assert client.post(f"/missions/{mission_id}/pause").status_code == 200
        _wait(lambda: all(_px4_mode(mixed, k) == (True, "LOITER") for k in PX4), 30,
              "Hold (AUTO.LOITER) while paused", mixed)  # fmt: skip
        assert client.post(f"/missions/{mission_id}/resume").status_code == 200
        _wait(lambda: all(_px4_mode(mixed, k) == (True, "OFFBOARD") for k in PX4), 30,
              "OFFBOARD again after resume", mixed)  # fmt: skip

    server = mixed.procs[0]
    server.send_signal(signal.SIGKILL)
    server.wait(timeout=10)
    _wait(lambda: all(_px4_mode(mixed, k)[1] in ("POSCTL", "RTL") for k in PX4), 20,
          "offboard lost: position mode", mixed)  # fmt: skip
    _wait(lambda: all(_px4_mode(mixed, k)[1] == "RTL" for k in PX4), 60,
          "datalink lost: RTL (NAV_DLL_ACT)", mixed)  # fmt: skip
    _wait(lambda: not any(_px4_mode(mixed, k)[0] for k in PX4), 120, "landed, disarmed", mixed)
    assert all(mixed.gcs.altitude(k) < 0.5 for k in PX4)

    log = (mixed.tmp / "server-restarted.log").open("w")
    restarted = subprocess.Popen(mixed.server_command(), stdout=log, stderr=subprocess.STDOUT)
    try:
        with mixed.client(30) as client:
            _wait(lambda: client.get("/health").status_code == 200, 120, "the restart", mixed)
            assert client.get(f"/missions/{mission_id}").json()["status"] == "interrupted"
            reply = client.post(f"/missions/{mission_id}/abort")
            assert reply.status_code == 200 and reply.json()["status"] == "aborted"
    finally:
        restarted.terminate()
        restarted.wait(timeout=30)
