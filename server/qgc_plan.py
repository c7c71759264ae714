"""QGroundControl ``.plan`` files in and out of missions.

A ``.plan`` (QGC's JSON plan format, ``fileType`` "Plan") holds a mission (its
``items``: SimpleItems with a MAV_CMD, a MAV_FRAME and seven params, lat/lon in
params 5 and 6, altitude in param 7), a ``geoFence`` (inclusion/exclusion polygons
of [lat, lon] vertices and circles) and ``rallyPoints`` ([lat, lon, alt] each).

In: every navigation waypoint (MAV_CMD_NAV_WAYPOINT, and the loiter-time items
QGC writes for a hold) becomes a target with one ``visit`` task; the geofence
becomes the mission's flight area, the rally points its rally list. Positions are
turned into mission ENU around the geodetic origin: ``plannedHomePosition``
(QGC writes the vehicle's home there; ``swarmlink sitl``'s vehicle 1 spawns at the
fleet's origin) unless the caller gives another. Other commands (take-off, land,
RTL, DO_ commands) are left to the server, which takes off and lands by itself;
ComplexItems (surveys) are refused.

Out: one vehicle's planned route as a ``.plan`` that QGC opens: a take-off, a
waypoint per task (holding for the task's service time), RTL, with the mission's
geofence and rally points.

Errors are :class:`server.errors.SubmissionError` 422s whose ``loc`` names the
field of the file (e.g. ``["body", "mission", "items", 3, "params"]``).
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from missions.frames import Geodetic, enu_to_geodetic, geodetic_to_enu
from missions.model import Mission, outside_area
from missions.plan import VehicleRoute
from server.errors import SubmissionError

M = mavlink2
MEDIA_TYPE = "application/vnd.qgroundcontrol.plan+json"
"""The Content-Type of a .plan submission (``?format=qgc-plan`` does the same)."""
VISIT_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME})
"""Mission items that become visit tasks."""
SKIPPED_COMMANDS = frozenset({
    M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_NAV_VTOL_TAKEOFF, M.MAV_CMD_NAV_VTOL_LAND,
})  # fmt: skip
"""Navigation items the server does itself (it takes off and lands every vehicle)."""
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
ABSOLUTE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
TERRAIN_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
VEHICLE_MULTIROTOR = M.MAV_TYPE_QUADROTOR
Loc = list[str | int]


def _fail(loc: Loc, msg: str) -> SubmissionError:
    return SubmissionError(422, msg, ["body", *loc])


def _get(obj: Any, key: str, loc: Loc, kind: type | tuple[type, ...], default: Any = ...) -> Any:
    """``obj[key]`` of type ``kind``; 422 at ``loc + [key]`` if missing (no default) or wrong."""
    if not isinstance(obj, dict):
        raise _fail(loc, "expected an object")
    if key not in obj:
        if default is ...:
            raise _fail([*loc, key], "field required")
        return default
    value = obj[key]
    if not isinstance(value, kind) or isinstance(value, bool) and bool not in _as_tuple(kind):
        raise _fail([*loc, key], f"expected {_name(kind)}, got {type(value).__name__}")
    return value


def _as_tuple(kind: type | tuple[type, ...]) -> tuple[type, ...]:
    return kind if isinstance(kind, tuple) else (kind,)


def _name(kind: type | tuple[type, ...]) -> str:
    return " or ".join(k.__name__ for k in _as_tuple(kind))


def _number(value: Any, loc: Loc) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(loc, f"expected a finite number, got {value!r}")
    return float(value)


def _latlon(value: Any, loc: Loc, size: int = 2) -> list[float]:
    """[lat, lon] (or [lat, lon, alt]) with lat/lon in range."""
    if not isinstance(value, list) or len(value) < size:
        raise _fail(loc, f"expected [latitude, longitude{', altitude' if size > 2 else ''}]")
    out = [_number(v, [*loc, i]) for i, v in enumerate(value[:size])]
    if not (-90.0 <= out[0] <= 90.0 and -180.0 <= out[1] <= 180.0):
        raise _fail(loc, f"latitude/longitude out of range: {out[:2]}")
    return out


def is_plan(data: Any) -> bool:
    """True if ``data`` looks like a .plan (or a submission wrapping one under ``plan``)."""
    return isinstance(data, dict) and (data.get("fileType") == "Plan" or "plan" in data)


def mission_from_plan(
    data: Any, vehicles: list[dict[str, Any]], origin: Geodetic | None = None
) -> dict[str, Any]:
    """The mission (as JSON for ``Mission.model_validate``) that a .plan submission describes.

    ``data`` is the .plan itself, or ``{"plan": <.plan>, "vehicles": [...], "name": ...,
    "hold_s": ..., "radius_m": ..., "takeoff_alt_m": ...}``; ``vehicles`` stand in when
    it names none.
    """
    extra: dict[str, Any] = {}
    loc: Loc = []
    if isinstance(data, dict) and "plan" in data:
        extra = {k: v for k, v in data.items() if k != "plan"}
        loc = ["plan"]
        data = data["plan"]
    if _get(data, "fileType", loc, str) != "Plan":
        raise _fail([*loc, "fileType"], 'expected "Plan" (a QGroundControl .plan file)')
    mission = _get(data, "mission", loc, dict)
    mloc = [*loc, "mission"]
    home = _latlon(_get(mission, "plannedHomePosition", mloc, list), [*mloc,
                   "plannedHomePosition"], 3)  # fmt: skip
    o: Geodetic = origin if origin is not None else (home[0], home[1], home[2])
    targets = _targets(_get(mission, "items", mloc, list), [*mloc, "items"], o, home[2])
    fence = _get(data, "geoFence", loc, dict, {})
    rally = _get(data, "rallyPoints", loc, dict, {})
    out: dict[str, Any] = {
        "name": "qgc-plan",
        **extra,
        "targets": targets,
        "flight_area": _zones(fence, [*loc, "geoFence"], o),
        "rally_points": _rally(rally, [*loc, "rallyPoints"], o, home[2]),
        "origin": list(o),
    }
    if not out.get("vehicles"):
        out["vehicles"] = vehicles
    if not targets:
        raise _fail([*mloc, "items"], "no waypoint to visit in the plan")
    return out


def _targets(items: list[Any], loc: Loc, origin: Geodetic, home_alt: float) -> list[dict]:
    targets: list[dict[str, Any]] = []
    for i, item in enumerate(items):
        iloc = [*loc, i]
        kind = _get(item, "type", iloc, str)
        if kind != "SimpleItem":
            raise _fail([*iloc, "type"], f"{kind} items are not supported (only SimpleItem)")
        command = int(_number(_get(item, "command", iloc, int), [*iloc, "command"]))
        if command in SKIPPED_COMMANDS or command not in VISIT_COMMANDS:
            continue
        frame = int(_number(_get(item, "frame", iloc, int), [*iloc, "frame"]))
        params = _get(item, "params", iloc, list)
        if len(params) != 7:
            raise _fail([*iloc, "params"], f"expected 7 params, got {len(params)}")
        lat, lon, alt = (_number(params[k], [*iloc, "params", k]) for k in (4, 5, 6))
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise _fail([*iloc, "params"], f"latitude/longitude out of range: {[lat, lon]}")
        up = _altitude(frame, alt, home_alt, [*iloc, "frame"])
        x, y, _ = geodetic_to_enu(lat, lon, origin[2], origin)
        number = item.get("doJumpId", i + 1)
        targets.append({"id": f"wp{number}", "position": [x, y, up]})
    return targets


def _altitude(frame: int, alt: float, home_alt: float, loc: Loc) -> float:
    """Height above home [m] of an item's altitude in ``frame``."""
    if frame in RELATIVE_FRAMES or frame in TERRAIN_FRAMES:
        return alt
    if frame in ABSOLUTE_FRAMES:
        return alt - home_alt
    raise _fail(loc, f"frame {frame} is not a global frame (relative, AMSL or terrain)")


def _zones(fence: dict[str, Any], loc: Loc, origin: Geodetic) -> list[dict[str, Any]]:
    zones: list[dict[str, Any]] = []
    for i, poly in enumerate(_get(fence, "polygons", loc, list, [])):
        ploc = [*loc, "polygons", i]
        vertices = _get(poly, "polygon", ploc, list)
        if len(vertices) < 3:
            raise _fail([*ploc, "polygon"], f"a polygon needs 3 vertices, got {len(vertices)}")
        points = []
        for k, v in enumerate(vertices):
            lat, lon = _latlon(v, [*ploc, "polygon", k])
            x, y, _ = geodetic_to_enu(lat, lon, origin[2], origin)
            points.append([x, y])
        zones.append({"inclusion": _get(poly, "inclusion", ploc, bool, True), "polygon": points})
    for i, entry in enumerate(_get(fence, "circles", loc, list, [])):
        cloc = [*loc, "circles", i]
        circle = _get(entry, "circle", cloc, dict)
        lat, lon = _latlon(_get(circle, "center", [*cloc, "circle"], list),
                           [*cloc, "circle", "center"])  # fmt: skip
        radius = _number(_get(circle, "radius", [*cloc, "circle"], (int, float)),
                         [*cloc, "circle", "radius"])  # fmt: skip
        if radius <= 0:
            raise _fail([*cloc, "circle", "radius"], f"radius must be > 0, got {radius}")
        x, y, _ = geodetic_to_enu(lat, lon, origin[2], origin)
        zones.append({"inclusion": _get(entry, "inclusion", cloc, bool, True),
                      "center": [x, y], "radius_m": radius})  # fmt: skip
    return zones


def _rally(rally: dict[str, Any], loc: Loc, origin: Geodetic, home_alt: float) -> list[list]:
    points = []
    for i, p in enumerate(_get(rally, "points", loc, list, [])):
        lat, lon, alt = _latlon(p, [*loc, "points", i], 3)
        x, y, _ = geodetic_to_enu(lat, lon, origin[2], origin)
        points.append([x, y, alt])  # QGC writes rally altitudes relative to home
    return points


# --- out ------------------------------------------------------------------------------


def plan_for_route(
    mission: Mission, route: VehicleRoute, start: tuple[float, float, float] | None,
    firmware: int = M.MAV_AUTOPILOT_PX4,
) -> dict[str, Any]:  # fmt: skip
    """One vehicle's route as a .plan: take-off, a waypoint per task, RTL; fence and rally.

    Raises:
        ValueError: The mission has no geodetic origin.
    """
    if mission.origin is None:
        raise ValueError("the mission has no geodetic origin (submit it as a .plan, or with "
                         "'origin': [lat, lon, alt])")  # fmt: skip
    origin: Geodetic = mission.origin

    def latlon(x: float, y: float) -> tuple[float, float]:
        lat, lon, _ = enu_to_geodetic(x, y, 0.0, origin)
        return (round(lat, 7), round(lon, 7))

    sx, sy, _ = start if start is not None else (0.0, 0.0, 0.0)
    home_lat, home_lon = latlon(sx, sy)
    items: list[dict[str, Any]] = []

    def item(command: int, params: list[float | None], alt: float) -> None:
        items.append({
            "type": "SimpleItem", "autoContinue": True, "command": command,
            "doJumpId": len(items) + 1, "frame": M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "params": params, "Altitude": alt, "AltitudeMode": 1, "AMSLAltAboveTerrain": None,
        })  # fmt: skip

    item(M.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, None, home_lat, home_lon, mission.takeoff_alt_m],
         mission.takeoff_alt_m)  # fmt: skip
    for task in route.tasks:
        lat, lon = latlon(task.position[0], task.position[1])
        hold = round(task.end_s - task.start_s, 3)
        item(M.MAV_CMD_NAV_WAYPOINT, [hold, mission.radius_m, 0, None, lat, lon,
                                      task.position[2]], task.position[2])  # fmt: skip
    item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, [0, 0, 0, 0, 0, 0, 0], 0)
    polygons, circles = [], []
    for zone in mission.flight_area:
        if zone.polygon is not None:
            polygons.append({"inclusion": zone.inclusion, "version": 1,
                             "polygon": [list(latlon(x, y)) for x, y in zone.polygon]})  # fmt: skip
        else:
            assert zone.center is not None and zone.radius_m is not None
            circles.append({"inclusion": zone.inclusion, "version": 1, "circle": {
                "center": list(latlon(*zone.center)), "radius": zone.radius_m}})  # fmt: skip
    rally = [[*latlon(x, y), z] for x, y, z in mission.rally_points]
    return {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "swarmlink",
        "mission": {
            "version": 2,
            "firmwareType": firmware,
            "vehicleType": VEHICLE_MULTIROTOR,
            "cruiseSpeed": mission.vehicle(route.vehicle_id).cruise_speed_mps,
            "hoverSpeed": mission.vehicle(route.vehicle_id).cruise_speed_mps,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [home_lat, home_lon, round(origin[2], 3)],
            "items": items,
        },
        "geoFence": {"version": 2, "polygons": polygons, "circles": circles},
        "rallyPoints": {"version": 2, "points": rally},
    }


def require_flight_area(mission: Mission) -> None:
    """422 naming the first target outside the mission's flight area."""
    for i, target in enumerate(mission.targets):
        zone = outside_area(mission.flight_area, target.position[0], target.position[1])
        if zone is not None:
            side = "outside an inclusion" if zone.inclusion else "inside an exclusion"
            raise SubmissionError(
                422, f"target {target.id!r} lies {side} zone of the flight area",
                ["body", "targets", i, "position"],
            )  # fmt: skip
