"""Local NED to WGS-84 in closed form, cheap enough for every telemetry message.

pymap3d's conversions take about 0.2 ms each on scalars (numpy on 0-d
arrays); streaming GLOBAL_POSITION_INT for a fleet spent more time there than
in the autopilots. This module does the same two steps with scalar math:
NED offset to ECEF through the home's tangent-plane rotation (cached per
home), then ECEF to geodetic with Heikkinen's exact closed form (no
iteration). `sitl.frames.ned_to_geodetic` is the public entry point; a test
holds it to pymap3d.
"""

from __future__ import annotations

import math
from functools import lru_cache

_A = 6378137.0
"""WGS-84 semi-major axis [m]."""
_F = 1.0 / 298.257223563
_B = _A * (1.0 - _F)
_E2 = _F * (2.0 - _F)
_EP2 = _E2 / (1.0 - _E2)

_Frame = tuple[float, float, float, float, float, float, float]


@lru_cache(maxsize=64)
def _tangent_frame(lat_deg: float, lon_deg: float, alt_m: float) -> _Frame:
    """Home's ECEF position [m] and the sines and cosines of its latitude and longitude."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    n = _A / math.sqrt(1.0 - _E2 * sl * sl)
    x0 = (n + alt_m) * cl * co
    y0 = (n + alt_m) * cl * so
    z0 = (n * (1.0 - _E2) + alt_m) * sl
    return (x0, y0, z0, sl, cl, so, co)


def ned_to_geodetic_fast(
    n: float, e: float, d: float, lat0_deg: float, lon0_deg: float, alt0_m: float
) -> tuple[float, float, float]:
    """NED offset [m] from a home (deg, deg, m) to (lat [deg], lon [deg], alt [m])."""
    x0, y0, z0, sl, cl, so, co = _tangent_frame(lat0_deg, lon0_deg, alt0_m)
    u = -d
    t = cl * u - sl * n
    x = x0 + co * t - so * e
    y = y0 + so * t + co * e
    z = z0 + sl * u + cl * n
    return _ecef_to_geodetic(x, y, z)


def _ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Heikkinen (1982): exact ECEF [m] to geodetic (deg, deg, m) away from the centre."""
    r2 = x * x + y * y
    r = math.sqrt(r2)
    z2 = z * z
    big_f = 54.0 * _B * _B * z2
    g = r2 + (1.0 - _E2) * z2 - _E2 * (_A * _A - _B * _B)
    c = _E2 * _E2 * big_f * r2 / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 / s + 1.0
    p = big_f / (3.0 * k * k * g * g)
    q = math.sqrt(1.0 + 2.0 * _E2 * _E2 * p)
    r0 = -(p * _E2 * r) / (1.0 + q) + math.sqrt(
        max(0.5 * _A * _A * (1.0 + 1.0 / q) - p * (1.0 - _E2) * z2 / (q * (1.0 + q)) - 0.5 * p * r2,
            0.0)
    )  # fmt: skip
    dr = r - _E2 * r0
    u = math.sqrt(dr * dr + z2)
    v = math.sqrt(dr * dr + (1.0 - _E2) * z2)
    zz = _B * _B * z / (_A * v)
    alt = u * (1.0 - _B * _B / (_A * v))
    lat = math.atan2(z + _EP2 * zz, r)
    lon = math.atan2(y, x)
    return (math.degrees(lat), math.degrees(lon), alt)
