"""QGroundControl .plan files in and out of the mission API (a hand-made plan in QGC's format)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pymap3d
import pytest
from fastapi.testclient import TestClient
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missions.frames import enu_to_geodetic, geodetic_to_enu
from server.qgc_plan import MEDIA_TYPE
from sitl.fleet import DEFAULT_HOME
from sitl.frames import enu_to_geodetic as sitl_enu_to_geodetic
from tests.server.test_missions_api import _connected

M = mavlink2
PLAN = json.loads((Path(__file__).parent / "qgc" / "field.plan").read_text())
ORIGIN = tuple(PLAN["mission"]["plannedHomePosition"])
WAYPOINTS = {"wp2": (20, 30, 15), "wp3": (-25, 40, 15), "wp4": (10, 60, 20), "wp6": (-10, 20, 12)}
"""The plan's waypoints [m, ENU] (wp6 is written AMSL), by doJumpId; the rest are skipped."""


def _post(client: TestClient, body: Any, **params: str) -> Any:
    return client.post("/api/v1/missions", content=json.dumps(body), params=params,
                       headers={"Content-Type": MEDIA_TYPE})  # fmt: skip


def test_geodetic_conversions_agree_with_the_simulators_both_ways() -> None:
    origin = (DEFAULT_HOME.lat_deg, DEFAULT_HOME.lon_deg, DEFAULT_HOME.alt_m)
    for x, y, z in ((0, 0, 0), (120.5, -80.25, 30.0), (-900.0, 700.0, 5.0)):
        lat, lon, alt = enu_to_geodetic(x, y, z, origin)
        assert (lat, lon, alt) == pytest.approx(sitl_enu_to_geodetic(x, y, z, DEFAULT_HOME),
                                                abs=1e-8)  # fmt: skip
        assert geodetic_to_enu(lat, lon, alt, origin) == pytest.approx((x, y, z), abs=1e-6)


def test_a_qgc_plan_flies_and_each_route_comes_back_as_a_plan(client: TestClient, fleet) -> None:
    fleet(2)
    _connected(client, 2)
    reply = _post(client, PLAN)
    assert reply.status_code == 201, reply.text
    mission_id = reply.json()["id"]
    routes = reply.json()["plan"]["routes"]
    tasks = {t["target_id"]: t for r in routes for t in r["tasks"]}
    assert set(tasks) == set(WAYPOINTS)  # waypoints only: take-off, speed and RTL are skipped
    for name, enu in WAYPOINTS.items():
        assert tasks[name]["kind"] == "visit"
        assert tasks[name]["position"] == pytest.approx(enu, abs=0.02)
    mission = client.app.state.service.store.mission(mission_id).submitted  # type: ignore[attr-defined]
    area = mission["flight_area"]
    assert [z["inclusion"] for z in area] == [True, False]
    assert area[0]["polygon"][0] == pytest.approx([-80, -80], abs=0.02)
    assert area[1]["center"] == pytest.approx([60, -60], abs=0.02) and area[1]["radius_m"] == 10
    assert [p[2] for p in mission["rally_points"]] == [20, 25]

    flown: dict[tuple[float, float], float] = {}
    for vehicle in (1, 2):
        out = client.get(f"/api/v1/missions/{mission_id}/vehicles/{vehicle}/plan")
        assert out.status_code == 200, out.text
        assert out.headers["content-type"].startswith(MEDIA_TYPE)
        plan = out.json()
        assert plan["fileType"] == "Plan" and plan["version"] == 1
        items = plan["mission"]["items"]
        assert items[0]["command"] == M.MAV_CMD_NAV_TAKEOFF
        assert items[-1]["command"] == M.MAV_CMD_NAV_RETURN_TO_LAUNCH
        assert [i["doJumpId"] for i in items] == list(range(1, len(items) + 1))
        for item in items[1:-1]:
            assert item["command"] == M.MAV_CMD_NAV_WAYPOINT and len(item["params"]) == 7
            assert item["frame"] == M.MAV_FRAME_GLOBAL_RELATIVE_ALT
            flown[(item["params"][4], item["params"][5])] = item["params"][6]
        assert _flat(plan["geoFence"]["polygons"][0]["polygon"]) == pytest.approx(
            _flat(PLAN["geoFence"]["polygons"][0]["polygon"]), abs=2e-7)  # fmt: skip
        circle = plan["geoFence"]["circles"][0]
        assert circle["circle"]["center"] == pytest.approx(
            PLAN["geoFence"]["circles"][0]["circle"]["center"], abs=2e-7)  # fmt: skip
        assert circle["inclusion"] is False and circle["circle"]["radius"] == 10
        assert _flat(plan["rallyPoints"]["points"]) == pytest.approx(
            _flat(PLAN["rallyPoints"]["points"]), abs=2e-7)  # fmt: skip
    # every waypoint of the file is in exactly one vehicle's plan, where the file put it
    assert len(flown) == len(WAYPOINTS)
    for x, y, z in WAYPOINTS.values():
        lat, lon, _ = pymap3d.enu2geodetic(x, y, 0, *ORIGIN)
        key = min(flown, key=lambda k, la=lat, lo=lon: abs(k[0] - la) + abs(k[1] - lo))
        assert key == pytest.approx((lat, lon), abs=2e-7)
        assert flown[key] == pytest.approx(z, abs=0.02)


def _flat(rows: list[list[float]]) -> list[float]:
    return [v for row in rows for v in row]


def _broken(path: list[str | int], value: Any) -> dict[str, Any]:
    plan = copy.deepcopy(PLAN)
    node: Any = plan
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return plan


@pytest.mark.parametrize(
    ("path", "value", "loc"),
    [
        (["fileType"], "Mission", ["body", "plan", "fileType"]),
        (["mission", "items"], KeyError, ["body", "plan", "mission", "items"]),
        (["mission", "items", 2, "params"], [0, 0, 0, 0, 47.3, 8.5],
         ["body", "plan", "mission", "items", 2, "params"]),
        (["mission", "items", 1, "params", 4], "north", ["body", "plan", "mission", "items", 1,
                                                         "params", 4]),
        (["mission", "items", 1, "frame"], M.MAV_FRAME_LOCAL_NED,
         ["body", "plan", "mission", "items", 1, "frame"]),
        (["mission", "items", 3, "type"], "ComplexItem", ["body", "plan", "mission", "items", 3,
                                                          "type"]),
        (["geoFence", "polygons", 0, "polygon"], [[47.39, 8.54], [47.40, 8.55]],
         ["body", "plan", "geoFence", "polygons", 0, "polygon"]),
        (["geoFence", "circles", 0, "circle", "radius"], -5,
         ["body", "plan", "geoFence", "circles", 0, "circle", "radius"]),
        (["rallyPoints", "points", 1], [47.39, 8.54], ["body", "plan", "rallyPoints", "points", 1]),
        (["mission", "plannedHomePosition"], [95.0, 8.5, 488.0],
         ["body", "plan", "mission", "plannedHomePosition"]),
    ],
)  # fmt: skip
def test_a_bad_plan_is_a_422_naming_the_field(
    client: TestClient, path: list[str | int], value: Any, loc: list[str | int]
) -> None:
    body = {"plan": _broken(path, value), "vehicles": [{"id": 1}, {"id": 2}]}
    reply = client.post("/api/v1/missions", json=body, params={"format": "qgc-plan"})
    assert reply.status_code == 422, reply.text
    assert reply.json()["detail"][0]["loc"] == loc, reply.json()


def test_a_waypoint_outside_the_geofence_is_a_422_naming_the_target(client: TestClient) -> None:
    lat, lon, _ = pymap3d.enu2geodetic(60, -60, 0, *ORIGIN)  # inside the exclusion circle
    plan = _broken(["mission", "items", 2, "params", 4], lat)
    plan["mission"]["items"][2]["params"][5] = lon
    reply = _post(client, {"plan": plan, "vehicles": [{"id": 1}]})
    assert reply.status_code == 422, reply.text
    detail = reply.json()["detail"][0]
    assert detail["loc"] == ["body", "targets", 1, "position"]
    assert "'wp3'" in detail["msg"] and "exclusion" in detail["msg"]
