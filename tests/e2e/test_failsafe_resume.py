"""A server killed mid-flight: every vehicle returns and lands by itself, and the mission resumes.

Real processes (SITL fleet, server), real UDP, a real database file. What the
vehicles did is read from an independent pymavlink listener on the
ground-station port, with each heartbeat stamped with the vehicle's own clock,
so the bound on the landing is in vehicle time and holds at any speed-up.
"""

from __future__ import annotations

import json
import math
import signal
import time
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.conftest import GroundStation, Stack, free_port
from tests.e2e.test_mission_lifecycle import _restart_server, _until

VEHICLES = 3
SPEEDUP = 10.0
DONE_AT_KILL = 3
"""Tasks done when the server is killed."""
RTL_ALT_M = 15.0
"""The vehicles' RTL_ALT (SITL default 1500 cm)."""
CLIMB_MPS, CRUISE_MPS, FINAL_DESCENT_MPS = 1.0, 2.0, 0.5
"""Slow bounds on RTL's climb, its flight home and its final descent (LAND_SPEED 50 cm/s)."""
RTL_LOITER_S = 5.0
"""RTL_LOIT_TIME over home before descending [s]."""
MARGIN_S = 10.0


class ClockedStation(GroundStation):
    """The ground-station listener, with each heartbeat stamped with the vehicle's clock."""

    def __init__(self, port: int) -> None:
        super().__init__(port)
        self.clock: dict[int, float] = {}
        """Latest time_boot_ms of each vehicle [s]."""
        self.beats: dict[int, list[tuple[float, bool, int]]] = defaultdict(list)
        """Per vehicle, each heartbeat's (vehicle time [s], armed, custom mode)."""

    def run(self) -> None:
        while not self._halt.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            k = msg.get_srcSystem()
            if msg.get_type() == "HEARTBEAT" and k in self.clock:
                armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
                self.beats[k].append((self.clock[k], armed, msg.custom_mode))
                self.states[k].append((armed, msg.custom_mode))
            elif msg.get_type() == "LOCAL_POSITION_NED":
                self.clock[k] = msg.time_boot_ms / 1000.0
                self.positions[k].append((msg.y, msg.x, -msg.z))


@pytest.fixture
def clocked_stack(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Stack]:
    """The stack, started in ``tmp_path`` (the SITL keeps its vehicles' parameters in ./data)."""
    monkeypatch.chdir(tmp_path)
    s = Stack(tmp_path, VEHICLES, SPEEDUP)
    s.gcs.conn.close()
    s.gcs = ClockedStation(free_port())
    s.start()
    try:
        yield s
    finally:
        s.stop()


def _mission() -> dict:
    waypoints = [[x, y, 6.0] for y in (12.0, 24.0, 36.0) for x in (-10.0, 0.0, 10.0)]
    vehicles = [{"id": k} for k in range(1, VEHICLES + 1)]
    return {"name": "killed", "hold_s": 1.0, "takeoff_alt_m": 6.0, "vehicles": vehicles,
            "waypoints": waypoints}  # fmt: skip


def _events(client: httpx.Client, mission_id: int) -> list[dict]:
    text = client.get(f"/missions/{mission_id}/events").text
    return [json.loads(x[6:]) for x in text.splitlines() if x.startswith("data: ")]


def _landed_at(gcs: ClockedStation, k: int, after_s: float) -> float | None:
    """Vehicle time of the first disarmed heartbeat after ``after_s``, if any."""
    return next((t for t, armed, _ in gcs.beats[k] if t > after_s and not armed), None)


@pytest.mark.slow
def test_killed_server_vehicles_return_and_land_then_the_mission_resumes(
    clocked_stack: Stack,
) -> None:
    stack = clocked_stack
    gcs: ClockedStation = stack.gcs  # type: ignore[assignment]
    with stack.client(30) as client:
        stack.wait_ready(client)
        reply = client.post("/missions", json=_mission())
        assert reply.status_code == 201, reply.text
        mission_id = reply.json()["id"]
        homes = {k: gcs.positions[k][-1] for k in range(1, VEHICLES + 1)}

        def mid_flight() -> bool:
            p = client.get(f"/missions/{mission_id}").json()["progress"]
            phases = {v["phase"] for v in p["vehicles"].values()}
            return p["tasks_done"] >= DONE_AT_KILL and phases == {"flying"}

        _until(mid_flight, 120, f"{DONE_AT_KILL} tasks done, all flying", stack)
        set_events = [e for e in _events(client, mission_id) if e["kind"] == "failsafe_set"]
        assert len(set_events) == VEHICLES, set_events
        timeout_v = float(set_events[0]["detail"].split(" after ")[1].split(" s")[0])
    server = stack.procs[0]
    server.send_signal(signal.SIGKILL)
    killed_wall = time.monotonic()
    killed_at = dict(gcs.clock)
    at_kill = {k: gcs.positions[k][-1] for k in killed_at}
    server.wait(timeout=10)
    assert all(gcs.beats[k][-1][1:] == (True, mavlink2.COPTER_MODE_GUIDED) for k in killed_at)

    _until(lambda: all(_landed_at(gcs, k, killed_at[k]) is not None for k in killed_at), 180,
           "every vehicle landed after the kill", stack)  # fmt: skip
    last_wall = time.monotonic() - killed_wall
    took = {}
    for k, t0 in killed_at.items():
        took[k] = _landed_at(gcs, k, t0) - t0  # type: ignore[operator]
        modes = [m for t, _, m in gcs.beats[k] if t > t0]
        assert mavlink2.COPTER_MODE_RTL in modes, (k, modes)
        x, y, z = at_kill[k]
        home = (max(0.0, RTL_ALT_M - z) / CLIMB_MPS + math.dist((x, y), homes[k][:2]) / CRUISE_MPS
                + RTL_LOITER_S + RTL_ALT_M / FINAL_DESCENT_MPS + MARGIN_S)  # fmt: skip
        assert timeout_v <= took[k] <= timeout_v + home, (k, took[k], timeout_v, home)
        assert math.dist(gcs.positions[k][-1][:2], homes[k][:2]) < 2.0, "landed at home"
    print(
        f"\nkill -> last landing: {max(took.values()):.1f} s vehicle time "
        f"(failsafe timeout {timeout_v:g} s), under {last_wall:.1f} s wall at speed-up "
        f"{SPEEDUP:g}; per vehicle {', '.join(f'{k}: {v:.1f} s' for k, v in sorted(took.items()))}"
    )

    restarted = _restart_server(stack)
    try:
        with stack.client(30) as client:
            _until(lambda: client.get("/health").status_code == 200, 120, "the restart", stack)
            assert client.get(f"/missions/{mission_id}").json()["status"] == "interrupted"
            _until(lambda: any(e["kind"] == "found" for e in _events(client, mission_id)), 60,
                   "what the restarted server found", stack)  # fmt: skip
            found = next(e for e in _events(client, mission_id) if e["kind"] == "found")
            assert found["detail"].count("disarmed") == VEHICLES, found
            reply = client.post(f"/missions/{mission_id}/resume")
            assert reply.status_code == 200, reply.text
            status = lambda: client.get(f"/missions/{mission_id}").json()["status"]  # noqa: E731
            _until(lambda: status() not in ("interrupted", "running"), 180,
                   "the resumed mission", stack)  # fmt: skip
            view = client.get(f"/missions/{mission_id}").json()
            assert view["status"] == "completed", view["progress"]
            events = _events(client, mission_id)
    finally:
        restarted.terminate()
        restarted.wait(timeout=60)
    done = [e["task_id"] for e in events if e["kind"] == "done"]
    assert sorted(done) == sorted(view["progress"]["tasks"]), "every task done exactly once"
    before = {e["task_id"] for e in events[: events.index(found)] if e["kind"] == "done"}
    assert len(before) >= DONE_AT_KILL
    assert all(not gcs.beats[k][-1][1] for k in killed_at), "all landed again"
