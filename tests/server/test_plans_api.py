"""``POST /plans``: planning without flying, for every registered allocator name."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient

import missions

EXAMPLES = Path(missions.__file__).parent / "examples"


def _with_positions(name: str) -> dict:
    mission = json.loads((EXAMPLES / name).read_text())
    for k, v in enumerate(mission["vehicles"]):
        v["position"] = [5.0 * k, 0.0, 0.0]
    return mission


def test_plan_without_vehicles_connected(client: TestClient) -> None:
    reply = client.post(
        "/api/v1/plans",
        params={"method": "hungarian"},
        json=_with_positions("heterogeneous_5x5.json"),
    )
    assert reply.status_code == 200, reply.text
    plan = reply.json()
    assert plan["method"] == "hungarian"
    assert plan["metrics"]["completion_rate"] == 1.0
    assert sum(len(r["tasks"]) for r in plan["routes"]) == 15
    assert client.get("/api/v1/missions").json() == []


def test_plan_needs_positions(client: TestClient) -> None:
    mission = json.loads((EXAMPLES / "waypoints_6x20.json").read_text())
    for v in mission["vehicles"]:
        del v["position"]
    reply = client.post("/api/v1/plans", json=mission)
    assert reply.status_code == 409
    assert "no position" in reply.json()["detail"]


def test_plan_unknown_method_is_422(client: TestClient) -> None:
    reply = client.post(
        "/api/v1/plans", params={"method": "magic"}, json=_with_positions("waypoints_6x20.json")
    )
    assert reply.status_code == 422
    assert "magic" in reply.text


def test_allocators_listed(client: TestClient) -> None:
    names = client.get("/api/v1/allocators").json()
    assert {"sequential", "hungarian"} <= set(names)
