"""`swarmlink up` with 20 vehicles and 60 waypoints completes every task.

At this size a loaded machine delays COMMAND_ACKs past a one-second wall-clock
wait; the take-off retried into a vehicle already climbing was rejected and its
tasks lost. The suite flies it at ``--speedup 10`` and as fast as possible
(``--speedup 0``, about 25 s on two cores).
"""

from __future__ import annotations

import json
import random
import re
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from tests.e2e.conftest import free_port, free_port_block

VEHICLES, WAYPOINTS = 20, 60


def fleet_mission(seed: int = 20) -> dict[str, object]:
    """20 vehicles on the SITL's spawn grid (rows of 10, 5 m apart), 60 seeded waypoints."""
    rng = random.Random(seed)
    vehicles = [
        {"id": k, "capabilities": {"visit": 1.0}, "cruise_speed_mps": 5.0,
         "max_range_m": 3000.0, "position": [5.0 * ((k - 1) % 10), 5.0 * ((k - 1) // 10), 0.0]}
        for k in range(1, VEHICLES + 1)
    ]  # fmt: skip
    area = ((-20.0, 65.0), (20.0, 80.0), (8.0, 14.0))
    waypoints = [[round(rng.uniform(lo, hi), 1) for lo, hi in area] for _ in range(WAYPOINTS)]
    return {"name": "waypoints-20x60", "radius_m": 2.0, "hold_s": 1.0, "takeoff_alt_m": 10.0,
            "vehicles": vehicles, "waypoints": waypoints}  # fmt: skip


@pytest.mark.slow
@pytest.mark.timeout(400)
@pytest.mark.parametrize("speedup", [10.0, 0.0])
def test_twenty_vehicles_sixty_waypoints_every_task_done(tmp_path: Path, speedup: float) -> None:
    mission = tmp_path / "fleet20.json"
    mission.write_text(json.dumps(fleet_mission()))
    cmd = [sys.executable, "-m", "server", "up", "--mission", str(mission),
           "--speedup", str(speedup), "--timeout", "300",
           "--http-port", str(free_port(socket.SOCK_STREAM)), "--mavlink-port", str(free_port()),
           "--gcs-port", str(free_port()), "--base-port", str(free_port_block(VEHICLES)),
           "--data-dir", str(tmp_path),
           # What this test is for is every task done at this size and speed; separation at
           # swarm size is tests/e2e/test_safety_filter.py's. At --speedup 0 (about 10x here)
           # the server's telemetry age in vehicle time outgrows what the filter assumes, and
           # an occasional pass at 1.4 m makes up exit 4; it is printed, and allowed here.
           "--allow-near-misses"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=380)
    server_log = (tmp_path / "server.log").read_text(errors="replace")
    assert done.returncode == 0, done.stdout + done.stderr[-3000:] + server_log[-3000:]
    assert re.search(rf"all\s+{WAYPOINTS}/{WAYPOINTS}", done.stdout), done.stdout
    rows = [line for line in done.stdout.splitlines() if re.match(r"\s+\d+\s+\d+/\d+", line)]
    assert len(rows) == VEHICLES and all(r.rstrip().endswith("landed") for r in rows)
    assert "vehicle_failed" not in server_log, re.findall(r".*vehicle_failed.*", server_log)[:5]
