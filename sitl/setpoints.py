"""Guided set-points: SET_POSITION_TARGET_LOCAL_NED / GLOBAL_INT decoded as ArduCopter does.

The type_mask picks position, velocity or both (velocity as feed-forward),
and yaw or yaw rate; the frames are the ones ArduCopter accepts. Everything
is turned into a `Target` in the simulator's ENU frame.
"""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

from sitl.autopilot import Target, Vec3
from sitl.frames import (
    Home,
    enu_to_ned,
    geodetic_to_ned,
    heading_to_local_ned,
    ned_to_enu,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
    yaw_rate_ned_to_enu,
)
from sitl.physics import RigidState

logger = logging.getLogger(__name__)

M = mavlink2
POS_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
)  # fmt: skip
VEL_IGNORE = (
    M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)  # fmt: skip
_AXIS_POS = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
             M.POSITION_TARGET_TYPEMASK_Z_IGNORE)  # fmt: skip
_AXIS_VEL = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
             M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)  # fmt: skip
LOCAL_FRAMES = frozenset({
    M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
    M.MAV_FRAME_BODY_OFFSET_NED,
})  # fmt: skip
GLOBAL_FRAMES = {
    M.MAV_FRAME_GLOBAL: "amsl", M.MAV_FRAME_GLOBAL_INT: "amsl",
    M.MAV_FRAME_GLOBAL_RELATIVE_ALT: "home", M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "home",
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT: "ground", M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: "ground",
}  # fmt: skip
"""Global frames and what their altitude is measured from."""


def local_target(msg: Message, s: RigidState) -> Target | None:
    """A SET_POSITION_TARGET_LOCAL_NED as a target, None if it cannot be flown."""
    frame = msg.coordinate_frame
    if frame not in LOCAL_FRAMES:
        logger.debug("set-point frame %d not supported", frame)
        return None
    here = enu_to_ned(s.x, s.y, s.z)
    pos, vel = (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz)
    if frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        yaw = yaw_enu_to_ned(s.yaw)
        pos, vel = heading_to_local_ned(*pos, yaw), heading_to_local_ned(*vel, yaw)
    if frame != M.MAV_FRAME_LOCAL_NED:
        pos = (pos[0] + here[0], pos[1] + here[1], pos[2] + here[2])
    return _target(msg, pos, vel, here)


def global_target(msg: Message, s: RigidState, origin: Home, home_z: float) -> Target | None:
    """A SET_POSITION_TARGET_GLOBAL_INT as a target, None if it cannot be flown.

    Args:
        msg: The message.
        s: The vehicle's state.
        origin: Geodetic origin of the shared local frame.
        home_z: The vehicle's home height in the local frame [m; ENU z].
    """
    ref = GLOBAL_FRAMES.get(msg.coordinate_frame)
    if ref is None:
        return None
    lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
    n, e, _ = geodetic_to_ned(lat, lon, origin.alt_m, origin)
    up = {"amsl": msg.alt - origin.alt_m, "home": home_z + msg.alt, "ground": msg.alt}[ref]
    return _target(msg, (n, e, -up), (msg.vx, msg.vy, msg.vz), enu_to_ned(s.x, s.y, s.z))


def _target(msg: Message, pos: Vec3, vel: Vec3, here: Vec3) -> Target | None:
    mask = msg.type_mask
    position = velocity = None
    if mask & POS_IGNORE != POS_IGNORE:
        p = [here[i] if mask & _AXIS_POS[i] else pos[i] for i in range(3)]
        position = ned_to_enu(p[0], p[1], p[2])
    if mask & VEL_IGNORE != VEL_IGNORE:
        v = [0.0 if mask & _AXIS_VEL[i] else vel[i] for i in range(3)]
        velocity = ned_to_enu(v[0], v[1], v[2])
    if position is None and velocity is None:
        return None
    if not all(math.isfinite(c) for c in (position or ()) + (velocity or ())):
        return None
    yaw = None if mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE else msg.yaw
    rate = None if mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else msg.yaw_rate
    yaw = yaw_ned_to_enu(yaw) if yaw is not None and math.isfinite(yaw) else None
    rate = yaw_rate_ned_to_enu(rate) if rate is not None and math.isfinite(rate) else None
    return Target(position=position, velocity=velocity, yaw=yaw, yaw_rate=rate)
