"""Frame conversions on the mission side: mission ENU <-> MAVLink local NED.

Missions are written in local ENU metres (x east, y north, z up) around home;
MAVLink's local frame is NED (x north, y east, z down) around the same origin.
Every sign flip the server needs lives here (the simulator keeps its own, as it
may not import this package).
"""

from __future__ import annotations

Vec3 = tuple[float, float, float]


def enu_to_ned(v: Vec3) -> Vec3:
    """ENU vector [m or m/s] -> NED vector."""
    east, north, up = v
    return (north, east, -up)


def ned_to_enu(v: Vec3) -> Vec3:
    """NED vector [m or m/s] -> ENU vector."""
    north, east, down = v
    return (east, north, -down)
