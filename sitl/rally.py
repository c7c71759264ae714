"""Where RTL goes: the nearest rally point, or home (ArduCopter's AP_Rally rules).

The nearest uploaded rally point (horizontal distance from where RTL starts)
is used unless RALLY_LIMIT_KM is set (> 0) and every rally point lies beyond
it, or RALLY_INCL_HOME is set and home is nearer; then RTL returns home.
Rally altitudes are above home, as ArduPilot stores them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.auto import item_point
from sitl.frames import Home
from sitl.mission import MissionItem

Vec3 = tuple[float, float, float]


def rally_points(items: Sequence[MissionItem], origin: Home) -> list[Vec3]:
    """The rally items of an uploaded rally list as (east, north, height above home) [m]."""
    return [
        item_point(item, origin, 0.0, (0.0, 0.0, 0.0))
        for item in items
        if item.command == mavlink2.MAV_CMD_NAV_RALLY_POINT and (item.x, item.y) != (0, 0)
    ]


def rtl_destination(
    here: Vec3, home: Vec3, rally: Sequence[Vec3], limit_km: float, include_home: bool
) -> Vec3:
    """Where an RTL that starts at `here` returns [m; ENU]: a rally point lifted onto home's
    altitude frame, or `home` itself."""
    if not rally:
        return home
    nearest = min(rally, key=lambda r: math.hypot(r[0] - here[0], r[1] - here[1]))
    dist = math.hypot(nearest[0] - here[0], nearest[1] - here[1])
    if limit_km > 0.0 and dist > 1000.0 * limit_km:
        return home
    if include_home and math.hypot(home[0] - here[0], home[1] - here[1]) <= dist:
        return home
    return (nearest[0], nearest[1], home[2] + nearest[2])
