"""A mission flown by the server on a mixed fleet: 3 ArduCopter and 3 PX4 vehicles in two SITL
processes (real processes, real UDP). The server picks each vehicle's autopilot adapter from
its heartbeat: GUIDED for ArduCopter; Hold, AUTO.TAKEOFF, then OFFBOARD for PX4, with PX4's
datalink-loss failsafe armed before flight. Every task is done, and done once."""

from __future__ import annotations

import json
import sys
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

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
    waypoints = [[x, y, 8.0] for y in (15.0, 30.0) for x in (-15.0, 0.0, 15.0, 30.0)]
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
