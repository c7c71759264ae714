"""Uploaded fence items (MAV_MISSION_TYPE_FENCE) as shapes to test a position against.

Inclusion polygons and circles: the vehicle must be inside every one of them;
exclusion polygons and circles: outside all. Points are in the local ENU
frame [m]; a polygon is the run of consecutive vertex items of one kind,
param1 giving its vertex count, as ArduPilot stores them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.frames import Home, geodetic_to_enu
from sitl.mission import MissionItem

M = mavlink2
Point = tuple[float, float]
_POLYGON = {
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True,
    M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False,
}
_CIRCLE = {M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}


@dataclass(frozen=True)
class Shape:
    """A polygon (vertices) or a circle (centre and radius); `inclusion` says which side is in."""

    inclusion: bool
    vertices: tuple[Point, ...] = ()
    centre: Point = (0.0, 0.0)
    radius_m: float = 0.0

    def contains(self, p: Point) -> bool:
        """True if `p` [m; EN] lies inside the shape."""
        if not self.vertices:
            return math.dist(p, self.centre) <= self.radius_m
        return _in_polygon(p, self.vertices)


def shapes(items: Sequence[MissionItem], origin: Home) -> list[Shape]:
    """The fence shapes of an uploaded fence list (items of other commands are skipped)."""
    out: list[Shape] = []
    i = 0
    while i < len(items):
        item = items[i]
        xy = _xy(item, origin)
        if item.command in _CIRCLE:
            out.append(Shape(_CIRCLE[item.command], centre=xy, radius_m=item.param1))
            i += 1
        elif item.command in _POLYGON:
            n = max(int(item.param1), 3)
            run = items[i : i + n]
            out.append(Shape(_POLYGON[item.command], tuple(_xy(v, origin) for v in run)))
            i += len(run)
        else:
            i += 1
    return out


def breached(found: Sequence[Shape], p: Point) -> bool:
    """True if `p` is outside an inclusion shape or inside an exclusion one."""
    return any(s.contains(p) != s.inclusion for s in found)


def _xy(item: MissionItem, origin: Home) -> Point:
    x, y, _ = geodetic_to_enu(item.x * 1e-7, item.y * 1e-7, origin.alt_m, origin)
    return (x, y)


def _in_polygon(p: Point, vertices: Sequence[Point]) -> bool:
    """Even-odd rule: a ray to the east crosses the boundary an odd number of times."""
    x, y = p
    inside = False
    n = len(vertices)
    for k in range(n):
        (x1, y1), (x2, y2) = vertices[k], vertices[(k + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside
