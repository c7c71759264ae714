"""The spine, end to end: SITL and server as real processes, the example mission over HTTP."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

import missions
from tests.e2e.conftest import Stack


def fly_to_the_end(stack: Stack, client: httpx.Client, mission: dict[str, Any]) -> dict[str, Any]:
    """Submit ``mission`` once the fleet is up; its view once it has ended (bounded wait)."""
    stack.wait_ready(client)
    reply = client.post("/missions", json=mission)
    assert reply.status_code == 201, reply.text
    mission_id = reply.json()["id"]
    deadline = time.monotonic() + 240
    view = client.get(f"/missions/{mission_id}").json()
    while view["status"] in ("planned", "running") and time.monotonic() < deadline:
        time.sleep(0.5)
        view = client.get(f"/missions/{mission_id}").json()
    return dict(view)


def fly(stack: Stack, client: httpx.Client, mission: dict[str, Any]) -> dict[str, Any]:
    """Submit ``mission`` once the fleet is up; wait (bounded) until it completes."""
    view = fly_to_the_end(stack, client, mission)
    assert view["status"] == "completed", (view["progress"], stack.logs())
    return view


def _when_all_down(client: httpx.Client, timeout_s: float) -> list[dict[str, Any]]:
    """The fleet once every vehicle reports disarmed below 0.5 m, or as it is at the deadline.

    The mission ends on each vehicle's disarm; the server's view of the last
    heartbeat and position may trail it.
    """
    deadline = time.monotonic() + timeout_s
    fleet = client.get("/vehicles").json()
    while time.monotonic() < deadline and not all(
        not v["armed"] and v["position"][2] < 0.5 for v in fleet
    ):
        time.sleep(0.1)
        fleet = client.get("/vehicles").json()
    return list(fleet)


EXAMPLE = Path(missions.__file__).parent / "examples" / "waypoints_6x20.json"


@pytest.mark.slow
def test_example_waypoint_mission_flown_end_to_end(stack) -> None:
    mission = json.loads(EXAMPLE.read_text())
    with stack.client(10) as client:
        view = fly(stack, client, mission)
        tasks = view["progress"]["tasks"]
        assert len(tasks) == 20 and all(t["status"] == "done" for t in tasks.values())
        assert all(
            r["phase"] == "landed" for r in view["results"]["vehicles"] if r["tasks_assigned"]
        )
        fleet = _when_all_down(client, 30)
    assert {v["id"] for v in fleet} == set(range(1, 7))
    assert not any(v["armed"] for v in fleet), fleet
    assert all(v["position"][2] < 0.5 for v in fleet), fleet
    assert stack.gcs.heartbeats >= set(range(1, 7))
    radius = mission["radius_m"]
    for route in view["plan"]["routes"]:
        for task in route["tasks"]:
            seen = stack.gcs.closest(route["vehicle_id"], tuple(task["position"]))
            assert seen <= radius, (route["vehicle_id"], task["task_id"], seen)


HETEROGENEOUS = Path(missions.__file__).parent / "examples" / "heterogeneous_5x5.json"


@pytest.mark.slow
@pytest.mark.parametrize("stack", [(5, 10.0)], indirect=True)
def test_heterogeneous_chains_flown_in_order(stack) -> None:
    """Recon -> strike -> assess at shared targets: chains done in order, every vehicle landed."""
    mission = json.loads(HETEROGENEOUS.read_text())
    with stack.client(10) as client:
        view = fly(stack, client, mission)
    tasks = view["progress"]["tasks"]
    assert len(tasks) == 15
    for task in tasks.values():
        assert task["status"] == "done"
        if task["predecessor"] is not None:
            before = tasks[task["predecessor"]]
            assert before["done_s"] + task["service_s"] <= task["done_s"] + 1e-6
    assert all(r["phase"] == "landed" for r in view["results"]["vehicles"])
