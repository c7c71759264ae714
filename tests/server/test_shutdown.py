"""Server shutdown with a mission in the air: the fleet lands, and nothing new flies."""

from __future__ import annotations

from fastapi.testclient import TestClient

from server.settings import Settings
from tests.server.conftest import open_client, wait_until
from tests.server.fake_vehicle import LAND
from tests.server.test_missions_api import _connected, _mission


def _start_holding(client: TestClient) -> int:
    reply = client.post(
        "/api/v1/missions", params={"method": "hungarian"}, json=_mission(hold_s=600.0)
    )
    assert reply.status_code == 201, reply.text
    return int(reply.json()["id"])


def test_shutdown_lands_every_vehicle_in_the_air(settings: Settings, fleet) -> None:
    with open_client(settings) as client:
        vehicles = fleet(2)
        _connected(client, 2)
        mission_id = _start_holding(client)
        wait_until(lambda: all(v.phase == "air" for v in vehicles), 20, "both in the air")
    # The app's lifespan has ended: its shutdown waited for the landings.
    for v in vehicles:
        assert (v.mode, v.armed, v.phase) == (LAND, False, "ground"), v.sysid
    with open_client(settings) as client:
        view = client.get(f"/api/v1/missions/{mission_id}").json()
    assert view["status"] == "interrupted"
    assert {p["phase"] for p in view["progress"]["vehicles"].values()} == {"landed"}


def test_a_stop_signal_refuses_new_missions_and_lands_at_once(settings: Settings, fleet) -> None:
    """What ``swarmlink serve`` does on a signal, before uvicorn's graceful wait."""
    with open_client(settings) as client:
        vehicles = fleet(2)
        _connected(client, 2)
        _start_holding(client)
        wait_until(lambda: all(v.phase == "air" for v in vehicles), 20, "both in the air")
        assert client.portal is not None
        client.portal.call(client.app.state.service.begin_stop)  # type: ignore[attr-defined]
        wait_until(lambda: all(v.phase == "ground" for v in vehicles), 20, "both landed")
        assert all(v.mode == LAND and not v.armed for v in vehicles)
        refused = client.post("/api/v1/missions", json=_mission())
        assert refused.status_code == 503 and "shutting down" in refused.text
