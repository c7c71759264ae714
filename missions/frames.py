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


Geodetic = tuple[float, float, float]
"""(latitude [deg], longitude [deg], altitude [m AMSL]), WGS-84."""


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float, origin: Geodetic) -> Vec3:
    """(lat [deg], lon [deg], alt AMSL [m]) to mission ENU [m] around ``origin``.

    The signature of ``sitl.frames.geodetic_to_enu`` (a test holds the two together).
    """
    import pymap3d  # only QGC plans need it

    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, *origin)
    return (float(e), float(n), float(u))


def enu_to_geodetic(x: float, y: float, z: float, origin: Geodetic) -> Geodetic:
    """Mission ENU [m] around ``origin`` to (lat [deg], lon [deg], alt AMSL [m])."""
    import pymap3d

    lat, lon, alt = pymap3d.enu2geodetic(x, y, z, *origin)
    return (float(lat), float(lon), float(alt))
