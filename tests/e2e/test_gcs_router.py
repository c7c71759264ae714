"""A ground station on the server's router port: real SITL, real server, real UDP.

The vehicles send only to the server (``--no-gcs``); the pymavlink ground station
listens on its port, as QGroundControl does on 14550, and the server's router
(``--gcs-router udpout:...``) sends it the whole fleet and the server's own
heartbeat. Through the router it reads a parameter and, mid-mission, switches
one vehicle to LOITER. As documented, the server treats a vehicle a ground
station took over as lost to the mission: it lets it go (it stays in LOITER)
and re-plans its open tasks onto the others, and the mission completes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from tests.e2e.conftest import Stack, running, until

VEHICLES = 3
SERVER = (250, 191)
TAKEN = 2
"""The vehicle the ground station switches to LOITER."""


@pytest.fixture
def routed_stack(tmp_path: Path) -> Iterator[Stack]:
    with running(Stack(tmp_path, VEHICLES, 10.0, router=True)) as s:
        yield s


def _reply(stack: Stack, kind: str, sysid: int, since: int) -> Any:
    """The first ``kind`` message from ``sysid`` among the replies heard after ``since``."""
    replies = list(stack.gcs.replies)[since:]
    return next((m for m in replies if m.get_type() == kind and m.get_srcSystem() == sysid), None)


def _mission() -> dict[str, Any]:
    """Nine waypoints, 20 s of vehicle time held at each: every vehicle has tasks left
    for a while after take-off."""
    waypoints = [[x, y, 8.0] for y in (15.0, 25.0, 35.0) for x in (-10.0, 0.0, 10.0)]
    vehicles = [{"id": k} for k in range(1, VEHICLES + 1)]
    return {"name": "router", "hold_s": 20.0, "takeoff_alt_m": 8.0, "vehicles": vehicles,
            "waypoints": waypoints}  # fmt: skip


def _events(client: httpx.Client, mission_id: int) -> list[dict[str, Any]]:
    text = client.get(f"/missions/{mission_id}/events").text
    return [json.loads(x[6:]) for x in text.splitlines() if x.startswith("data: ")]


@pytest.mark.slow
def test_ground_station_on_the_router_sees_the_fleet_and_takes_one_vehicle(
    routed_stack: Stack,
) -> None:
    stack, gcs = routed_stack, routed_stack.gcs
    with stack.client(30) as client:
        stack.wait_ready(client)
        everyone = {(k, 1) for k in range(1, VEHICLES + 1)} | {SERVER}
        until(lambda: everyone <= gcs.components, 30, f"heartbeats of {everyone}", stack)

        since = len(gcs.replies)
        gcs.send(gcs.conn.mav.param_request_read_encode(1, 1, b"SYSID_THISMAV", -1))
        value = until(lambda: _reply(stack, "PARAM_VALUE", 1, since), 10, "a PARAM_VALUE", stack)
        assert value.param_id == "SYSID_THISMAV" and value.param_value == 1.0

        reply = client.post("/missions", json=_mission())
        assert reply.status_code == 201, reply.text
        mission_id = reply.json()["id"]

        def all_flying() -> bool:
            p = client.get(f"/missions/{mission_id}").json()["progress"]
            return {v["phase"] for v in p["vehicles"].values()} == {"flying"}

        until(all_flying, 120, "every vehicle flying its route", stack)
        before = client.get(f"/missions/{mission_id}").json()["progress"]
        open_tasks = [t for t, task in before["tasks"].items()
                      if task["vehicle_id"] == TAKEN and task["status"] != "done"]  # fmt: skip
        assert open_tasks, before["tasks"]

        since = len(gcs.replies)
        gcs.send(gcs.conn.mav.command_long_encode(
            TAKEN, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink2.COPTER_MODE_LOITER, 0, 0, 0, 0, 0,
        ))  # fmt: skip
        ack = until(lambda: _reply(stack, "COMMAND_ACK", TAKEN, since), 10, "the ACK", stack)
        assert (ack.target_system, ack.target_component) == (255, 190)
        assert ack.command == mavlink2.MAV_CMD_DO_SET_MODE
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED

        status = lambda: client.get(f"/missions/{mission_id}").json()["status"]  # noqa: E731
        until(lambda: status() not in ("planned", "running"), 240, "the mission's end", stack)
        view = client.get(f"/missions/{mission_id}").json()
        events = _events(client, mission_id)

    assert view["status"] == "completed", (view["progress"], stack.logs())
    taken = [e for e in events if e["kind"] == "vehicle_taken"]
    assert [e["vehicle_id"] for e in taken] == [TAKEN], taken
    assert "LOITER" in taken[0]["detail"]
    later = events[events.index(taken[0]) :]
    assert any(e["kind"] == "replanned" for e in later), later
    done = [e for e in events if e["kind"] == "done"]
    assert sorted(e["task_id"] for e in done) == sorted(view["progress"]["tasks"])
    moved = [e for e in done if e["task_id"] in open_tasks and e["vehicle_id"] != TAKEN]
    assert moved, "the taken vehicle's open tasks were finished by the others"
    assert view["progress"]["vehicles"][str(TAKEN)]["phase"] == "lost"
    armed, mode = gcs.states[TAKEN][-1]
    assert armed and mode == mavlink2.COPTER_MODE_LOITER, "left to the ground station"
