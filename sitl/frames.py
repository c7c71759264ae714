"""Frame conversions: the only module of `sitl` that flips a sign.

Frames used by the simulator and by MAVLink:

* ENU world (simulator, PyBullet): x east, y north, z up [m].
* NED local (MAVLink ``LOCAL_POSITION_NED``): x north, y east, z down [m],
  origin at the fleet's home.
* FLU body (PyBullet bodies): x forward, y left, z up.
* FRD body (MAVLink attitude and body rates): x forward, y right, z down.
* Geodetic WGS-84: latitude and longitude [deg], altitude above mean sea
  level [m] (ellipsoid height is used as AMSL; the difference is a constant
  offset that cancels in every relative quantity).

Yaw in ENU is measured counter-clockwise from east; yaw in NED is clockwise
from north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d
from scipy.spatial.transform import Rotation

from sitl.geodesy import ned_to_geodetic_fast

Vec3 = tuple[float, float, float]

_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the shared local frames (WGS-84)."""

    lat_deg: float
    """Latitude [deg]."""
    lon_deg: float
    """Longitude [deg]."""
    alt_m: float
    """Altitude above mean sea level [m]."""


def enu_to_ned(x: float, y: float, z: float) -> Vec3:
    """ENU vector (position [m] or velocity [m/s]) to NED."""
    return (y, x, -z)


def ned_to_enu(n: float, e: float, d: float) -> Vec3:
    """NED vector (position [m] or velocity [m/s]) to ENU."""
    return (e, n, -d)


def flu_to_frd(x: float, y: float, z: float) -> Vec3:
    """Body FLU vector (e.g. body rates [rad/s]) to body FRD."""
    return (x, -y, -z)


def wrap_pi(angle: float) -> float:
    """Wrap an angle [rad] into [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def yaw_enu_to_ned(yaw_enu: float) -> float:
    """Heading [rad] counter-clockwise from east to clockwise from north."""
    return wrap_pi(_HALF_PI - yaw_enu)


def yaw_ned_to_enu(yaw_ned: float) -> float:
    """Heading [rad] clockwise from north to counter-clockwise from east."""
    return wrap_pi(_HALF_PI - yaw_ned)


_ENU_TO_NED = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_FRD_TO_FLU = Rotation.from_matrix([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def quat_enu_flu_to_euler_ned_frd(qx: float, qy: float, qz: float, qw: float) -> Vec3:
    """Attitude quaternion (PyBullet x, y, z, w; FLU body in ENU world) to Euler.

    Returns:
        (roll, pitch, yaw) [rad] of the FRD body in the NED world, the
        aerospace Z-Y-X convention MAVLink ``ATTITUDE`` uses; yaw in [-pi, pi).
    """
    r_ned_frd = _ENU_TO_NED * Rotation.from_quat([qx, qy, qz, qw]) * _FRD_TO_FLU
    yaw, pitch, roll = r_ned_frd.as_euler("ZYX")
    return (float(roll), float(pitch), wrap_pi(float(yaw)))


def rot_enu_flu_to_euler_ned_frd(rot: list[float]) -> Vec3:
    """`quat_enu_flu_to_euler_ned_frd` from the row-major FLU-in-ENU rotation matrix.

    Closed form, cheap enough for every telemetry sample of every vehicle.
    """
    roll = math.atan2(rot[7], rot[8])
    pitch = math.asin(max(-1.0, min(1.0, rot[6])))
    yaw = math.atan2(rot[0], rot[3])
    return (roll, pitch, yaw)


def euler_ned_frd_to_quat_enu_flu(
    roll: float, pitch: float, yaw: float
) -> tuple[float, float, float, float]:
    """Inverse of `quat_enu_flu_to_euler_ned_frd`: Euler [rad] to PyBullet (x, y, z, w)."""
    r_ned_frd = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    q = (_ENU_TO_NED.inv() * r_ned_frd * _FRD_TO_FLU.inv()).as_quat()
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def ned_to_geodetic(n: float, e: float, d: float, home: Home) -> Vec3:
    """Local NED position [m] around `home` to (lat [deg], lon [deg], alt AMSL [m])."""
    return ned_to_geodetic_fast(n, e, d, home.lat_deg, home.lon_deg, home.alt_m)


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> Vec3:
    """(lat [deg], lon [deg], alt AMSL [m]) to local NED position [m] around `home`."""
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    return (float(n), float(e), float(d))


def enu_to_geodetic(x: float, y: float, z: float, home: Home) -> Vec3:
    """Simulator ENU position [m] to (lat [deg], lon [deg], alt AMSL [m])."""
    return ned_to_geodetic(*enu_to_ned(x, y, z), home)


def geodetic_to_enu(lat_deg: float, lon_deg: float, alt_m: float, home: Home) -> Vec3:
    """(lat [deg], lon [deg], alt AMSL [m]) to simulator ENU position [m]."""
    return ned_to_enu(*geodetic_to_ned(lat_deg, lon_deg, alt_m, home))


def yaw_rate_ned_to_enu(rate: float) -> float:
    """Heading rate [rad/s] clockwise (NED) to counter-clockwise (ENU)."""
    return -rate


def yaw_rate_enu_to_ned(rate: float) -> float:
    """Heading rate [rad/s] counter-clockwise (ENU) to clockwise (NED)."""
    return -rate


def heading_to_local_ned(fwd: float, right: float, down: float, yaw_ned: float) -> Vec3:
    """Vector in the vehicle's heading frame (MAV_FRAME_BODY_NED) to local NED."""
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return (c * fwd - s * right, s * fwd + c * right, down)
