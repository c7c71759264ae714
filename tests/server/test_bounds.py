"""Input and time bounds: non-finite numbers, the plan time cap, the bounded planning pool."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from server.planning import PlanningPool, niceness
from server.settings import Settings
from tests.server.conftest import free_udp_port, open_client, wait_until
from tests.server.test_plans_api import _with_positions


@pytest.mark.parametrize("path", ["/api/v1/plans", "/api/v1/missions"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_a_non_finite_coordinate_is_422_naming_the_field(
    client: TestClient, path: str, bad: float
) -> None:
    mission = _with_positions("heterogeneous_5x5.json")
    mission["targets"][2]["position"][1] = bad
    body = json.dumps(mission)  # Python's json writes NaN and Infinity, as many clients do
    reply = client.post(path, content=body, headers={"Content-Type": "application/json"})
    assert reply.status_code == 422, reply.text
    (error,) = reply.json()["detail"]
    assert error["loc"] == ["body", "targets", 2, "position", 1]
    assert "finite" in error["msg"], error
    assert client.get("/api/v1/missions").json() == []


def test_a_non_finite_time_limit_is_422(client: TestClient) -> None:
    mission = _with_positions("heterogeneous_5x5.json")
    for bad in ("inf", "nan"):
        reply = client.post("/api/v1/plans", params={"time_limit_s": bad}, json=mission)
        assert reply.status_code == 422, reply.text
        assert reply.json()["detail"][0]["loc"] == ["query", "time_limit_s"]


def test_settings_refuse_an_endless_plan_budget() -> None:
    with pytest.raises(ValueError, match="plan_time_limit_s"):
        Settings(plan_time_limit_s=float("inf"))


def test_every_plan_is_capped_at_the_setting() -> None:
    pool = PlanningPool(1, 0, 2.0)
    try:
        assert pool.limit(100000.0) == 2.0
        assert pool.limit(0.5) == 0.5
        assert pool.limit(None) == 2.0
    finally:
        pool.close()


def test_a_long_plan_request_gets_the_server_budget(tmp_path: Path) -> None:
    settings = Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"], data_dir=tmp_path, plan_time_limit_s=1.0
    )
    with open_client(settings) as client:
        reply = client.post(
            "/api/v1/plans",
            params={"method": "lns", "time_limit_s": 100000},
            json=_with_positions("heterogeneous_5x5.json"),
            timeout=60,
        )
    assert reply.status_code == 200, reply.text
    # lns spends its whole budget; the budget it got is the server's, not the 100000 s asked
    assert reply.json()["metrics"]["wall_time_s"] < 1.0 + 5.0


def test_plans_beyond_the_pool_and_its_queue_get_429(tmp_path: Path) -> None:
    settings = Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"],
        data_dir=tmp_path,
        plan_workers=1,
        plan_queue=0,
        plan_time_limit_s=3.0,
    )
    mission = _with_positions("heterogeneous_5x5.json")
    with open_client(settings) as client:
        first: list[httpx.Response] = []
        worker = threading.Thread(
            target=lambda: first.append(
                client.post("/api/v1/plans", params={"method": "lns"}, json=mission, timeout=60)
            )
        )
        worker.start()
        planner = client.app.state.service.planner  # type: ignore[attr-defined]
        wait_until(lambda: planner.in_hand == 1, 10, "the first plan to be in hand")
        second = client.post("/api/v1/plans", params={"method": "hungarian"}, json=mission)
        worker.join(timeout=60)
    assert second.status_code == 429, second.text
    assert "Retry-After" in second.headers
    assert first and first[0].status_code == 200, first


def test_planning_workers_run_below_the_server() -> None:
    """Busy planners must not take the CPU from the control tick and the HTTP API."""
    pool = PlanningPool(1, 0, 2.0, nice=5)
    try:
        worker = pool._pool.schedule(niceness).result(timeout=60)
        assert worker == min(19, niceness() + 5)
    finally:
        pool.close()
