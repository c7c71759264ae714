"""MAVLink 2 signing end to end: the SITL and the server with one key fly a mission; a server
with another key hears nothing it can use and reports the vehicles not connected."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.e2e.conftest import Stack, running, until

KEY = "0123456789abcdef" * 4
"""64 hex digits: the key itself, as the SITL's --signing-key takes it."""
VEHICLES = 2


@pytest.fixture
def signed_stack(tmp_path: Path) -> Iterator[Stack]:
    with running(Stack(tmp_path, VEHICLES, 10.0, signing_key=KEY, server_key=KEY)) as s:
        yield s


MISSION = {
    "name": "signed", "hold_s": 1.0, "takeoff_alt_m": 6.0,
    "vehicles": [{"id": k} for k in range(1, VEHICLES + 1)],
    "waypoints": [[-5.0, 12.0, 6.0], [5.0, 12.0, 6.0], [0.0, 20.0, 6.0]],
}  # fmt: skip


@pytest.mark.slow
def test_signed_fleet_flies_and_a_wrong_key_hears_nothing(signed_stack: Stack) -> None:
    stack = signed_stack
    with stack.client(30) as client:
        stack.wait_ready(client)
        reply = client.post("/missions", json=MISSION)
        assert reply.status_code == 201, reply.text
        mission_id = reply.json()["id"]
        view = until(
            lambda: (v := client.get(f"/missions/{mission_id}").json())["status"]
            not in ("planned", "running") and v,
            180, "the signed mission's end", stack,
        )  # fmt: skip
        assert view["status"] == "completed", view["progress"]
        assert client.get("/health").json()["mavlink"].get("rejected", 0) == 0

    server = stack.procs[0]
    server.terminate()
    server.wait(timeout=60)
    stack.server_key = "f" * 64  # same fleet, same ports, another key
    log = (stack.tmp / "server-wrong-key.log").open("w")
    wrong = subprocess.Popen(stack.server_command(), stdout=log, stderr=subprocess.STDOUT)
    try:
        with stack.client(30) as client:
            # Each vehicle heartbeats once a second and streams telemetry: 50 packets
            # rejected means the server has been hearing the fleet for a while.
            until(lambda: client.get("/health").json()["mavlink"].get("rejected", 0) >= 50,
                   60, "the wrongly signed traffic to reach the server", stack)  # fmt: skip
            assert client.get("/vehicles").json() == []
            reply = client.post("/missions", json=MISSION)
            assert reply.status_code == 409 and "no vehicle is connected" in reply.text
            assert client.get("/health").json()["mavlink"].get("accepted", 0) == 0
    finally:
        wrong.terminate()
        wrong.wait(timeout=60)
