"""The safety filter end to end: real SITL and server processes, UDP MAVLink, `swarmlink up`.

* A head-on crossing flown by the ``guidance`` controller, which knows nothing of other
  vehicles: the two would meet nose to nose at cruise speed, so the filter must act, and
  the mission ends with no near-miss.
* Without the filter (``--no-safety-filter``) a close pass is a near-miss: `up` exits 4 and
  prints the incident (``--allow-near-misses``: `tests/server/test_incidents.py`).
* Fifty vehicles on plain waypoints, through real processes: every task done, no near-miss
  (a few minutes on two cores, so it runs with ``SWARMLINK_E2E_HEAVY=1``; the README's
  figures for the 50- and 200-vehicle missions come from `benchmarks/controller/swarm_e2e.md`).
"""

from __future__ import annotations

import json
import os
import random
import re
import socket
import sqlite3
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.e2e.conftest import free_port, free_port_block

pytestmark = pytest.mark.slow

CROSSING: dict[str, Any] = {
    "name": "head-on",
    "hold_s": 1.0,
    "radius_m": 2.0,
    "takeoff_alt_m": 10.0,
    "vehicles": [
        {"id": 1, "capabilities": {"east": 1.0}, "cruise_speed_mps": 5.0,
         "max_range_m": 2000.0, "position": [0.0, 0.0, 0.0]},
        {"id": 2, "capabilities": {"west": 1.0}, "cruise_speed_mps": 5.0,
         "max_range_m": 2000.0, "position": [5.0, 0.0, 0.0]},
    ],
    "targets": [
        {"id": "E", "position": [45.0, 0.0, 10.0], "tasks": [{"kind": "east"}]},
        {"id": "W", "position": [-40.0, 0.0, 10.0], "tasks": [{"kind": "west"}]},
    ],
}  # fmt: skip
"""Vehicle 1 must fly east over vehicle 2's start, vehicle 2 west over vehicle 1's: one line,
one altitude, opposite directions."""


def _up(tmp_path: Path, mission: dict[str, Any], vehicles: int, *extra: str,
        timeout_s: float = 300.0, speedup: float = 5.0) -> subprocess.CompletedProcess[str]:
    """`swarmlink up` at ``speedup`` (5, its default: as fast as possible, the server's
    telemetry age in vehicle time grows with the speed-up past what the filter assumes)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    path = tmp_path / "mission.json"
    path.write_text(json.dumps(mission))
    cmd = [sys.executable, "-m", "server", "up", "--mission", str(path), "--speedup", str(speedup),
           "--timeout", str(timeout_s), "--http-port", str(free_port(socket.SOCK_STREAM)),
           "--mavlink-port", str(free_port()), "--gcs-port", str(free_port()),
           "--base-port", str(free_port_block(vehicles)), "--data-dir", str(tmp_path), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s + 60)


def _results(tmp_path: Path) -> dict[str, Any]:
    with sqlite3.connect(tmp_path / "swarmlink.db") as db:
        (raw,) = db.execute("SELECT results FROM missions ORDER BY id DESC LIMIT 1").fetchone()
    return json.loads(raw)  # type: ignore[no-any-return]


def _events(tmp_path: Path, kind: str) -> list[str]:
    with sqlite3.connect(tmp_path / "swarmlink.db") as db:
        rows = db.execute("SELECT detail FROM events WHERE kind = ?", (kind,)).fetchall()
    return [r[0] for r in rows]


@pytest.mark.timeout(300)
def test_the_filter_acts_on_a_head_on_crossing_and_keeps_the_pair_apart(tmp_path: Path) -> None:
    done = _up(tmp_path, CROSSING, 2, "--controller", "guidance")
    log = (tmp_path / "server.log").read_text(errors="replace")
    assert done.returncode == 0, done.stdout + done.stderr[-2000:] + log[-3000:]
    results = _results(tmp_path)
    assert results["tasks_done"] == 2
    assert results["near_misses"] == 0 and results["incidents"] == []
    assert results["min_separation_m"] >= 1.5
    assert results["safety_filter"]["on"] and results["safety_filter"]["ticks_changed"] > 0
    assert re.search(r"safety filter: on, changed set-points on [1-9]\d* of", done.stdout)
    assert len(_events(tmp_path, "limits")) == 2  # WPNAV_* read from both vehicles


PASSING: dict[str, Any] = {
    **CROSSING,
    "name": "close-pass",
    "vehicles": [CROSSING["vehicles"][0], {**CROSSING["vehicles"][1], "id": 5,
                                           "position": [20.0, 0.0, 0.0]}],
    "targets": [
        {"id": "E", "position": [25.0, 1.3, 10.0], "tasks": [{"kind": "east"}]},
        {"id": "W", "position": [-5.0, -1.3, 10.0], "tasks": [{"kind": "west"}]},
    ],
}
"""Vehicles 1 and 5 (20 m apart on the spawn row) fly toward each other on lines that pass
about 1 m apart mid-way: inside the 1.5 m near-miss distance, clear of contact (0.6 m)."""


@pytest.mark.timeout(300)
def test_without_the_filter_a_close_pass_is_a_near_miss_and_up_exits_4(tmp_path: Path) -> None:
    done = _up(tmp_path, PASSING, 5, "--controller", "guidance", "--no-safety-filter")
    assert done.returncode == 4, done.stdout + done.stderr[-2000:]
    assert "near-miss incident" in done.stderr
    assert "safety filter: OFF" in done.stdout
    results = _results(tmp_path)
    assert results["near_misses"] >= 1 and len(results["incidents"]) == results["near_misses"]
    incident = results["incidents"][0]
    assert incident["vehicles"] == [1, 5] and 0.6 < incident["distance_m"] < 1.5
    assert incident["phases"] == ["flying", "flying"]
    assert re.search(r"^\s+1\s+[\d.]+\s+1-5\s+[\d.]+\s+flying/flying", done.stdout, re.M)
    assert len(_events(tmp_path, "near_miss")) == results["near_misses"]



def fleet_mission(vehicles: int = 50, waypoints: int = 100, seed: int = 50) -> dict[str, Any]:
    """``vehicles`` on the SITL's spawn grid (rows of 10, 5 m apart), waypoints drawn
    uniformly over a field beyond it at 8-12 m: the issue's plain waypoint mission, smaller."""
    rng = random.Random(seed)
    fleet = [
        {"id": k, "capabilities": {"visit": 1.0}, "cruise_speed_mps": 5.0,
         "max_range_m": 3000.0, "position": [5.0 * ((k - 1) % 10), 5.0 * ((k - 1) // 10), 0.0]}
        for k in range(1, vehicles + 1)
    ]  # fmt: skip
    area = ((-30.0, 80.0), (35.0, 110.0), (8.0, 12.0))
    points = [[round(rng.uniform(lo, hi), 1) for lo, hi in area] for _ in range(waypoints)]
    return {"name": f"waypoints-{vehicles}x{waypoints}", "radius_m": 2.0, "hold_s": 1.0,
            "takeoff_alt_m": 10.0, "vehicles": fleet, "waypoints": points}


@pytest.mark.timeout(600)
@pytest.mark.skipif(not os.environ.get("SWARMLINK_E2E_HEAVY"),
                    reason="50 vehicles take minutes on two cores: set SWARMLINK_E2E_HEAVY=1")
def test_fifty_vehicles_fly_every_task_with_no_near_miss(tmp_path: Path) -> None:
    done = _up(tmp_path, fleet_mission(), 50, "--method", "mtsp_makespan", timeout_s=480.0)
    log = (tmp_path / "server.log").read_text(errors="replace")
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:] + log[-3000:]
    assert re.search(r"all\s+100/100", done.stdout), done.stdout[-2000:]
    results = _results(tmp_path)
    assert results["near_misses"] == 0, results["incidents"][:5]
    assert results["min_separation_m"] >= 1.5
    assert "vehicle_failed" not in log, re.findall(r".*vehicle_failed.*", log)[:5]
