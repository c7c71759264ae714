"""ArduCopter emulation: modes, arming, take-off, landing, RTL and failsafes.

The state machine of one vehicle, independent of sockets and of MAVLink
encoding: the link layer turns messages into calls here, and every control
step `Copter.update` turns the state into a `Target` for the autopilot.
Positions are in the simulator's ENU frame [m], ground reference point, with
z = 0 on the ground. Times are sim time [s].
"""

from __future__ import annotations

import logging
import math
from enum import IntEnum

from sitl.autopilot import Target, Vec3
from sitl.battery import Battery
from sitl.params import ParamTable
from sitl.physics import RigidState

logger = logging.getLogger(__name__)

GROUND_Z_M = 0.08
"""Height below which a slow vehicle counts as on the ground [m]."""
AIRBORNE_Z_M = 0.3
"""Height above which a vehicle taking off accepts guided set-points [m]."""


class Mode(IntEnum):
    """ArduCopter flight modes (HEARTBEAT custom_mode numbers)."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9


class Result(IntEnum):
    """Outcome of a command, numbered as MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class LandedState(IntEnum):
    """Landed state, numbered as MAV_LANDED_STATE."""

    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Copter:
    """Flight state of one vehicle.

    Args:
        params: The vehicle's parameter table (ArduCopter units).
        battery: The vehicle's battery.
        home_enu: Where RTL returns to: the vehicle's spawn point [m; ENU].
    """

    def __init__(self, params: ParamTable, battery: Battery, home_enu: Vec3) -> None:
        self.params = params
        self.battery = battery
        self.home_enu = home_enu
        self.mode = Mode.STABILIZE
        self.armed = False
        self.landed = LandedState.ON_GROUND
        self._hold: Vec3 = home_enu
        self._guided: Target | None = None
        self._setpoint_t = 0.0
        self._takeoff_alt = 0.0
        self._rtl_phase = ""
        self._still_since: float | None = None
        self._armed_at = 0.0
        self._battery_fs = False
        self._now = 0.0
        self._z = 0.0

    @property
    def flying(self) -> bool:
        """True once the vehicle has left the ground."""
        return self.landed in (LandedState.IN_AIR, LandedState.LANDING) or (
            self.landed is LandedState.TAKEOFF and self._z > AIRBORNE_Z_M
        )

    def arm(self, force: bool = False) -> Result:
        """Arm the motors; only on the ground and not in an automatic mode."""
        if self.armed:
            return Result.ACCEPTED
        if not force and (
            self.landed is not LandedState.ON_GROUND
            or self.mode in (Mode.AUTO, Mode.RTL, Mode.LAND)
        ):
            return Result.DENIED
        self.armed, self._armed_at = True, self._now
        logger.info("armed in %s", self.mode.name)
        return Result.ACCEPTED

    def disarm(self, force: bool = False) -> Result:
        """Stop the motors; in the air only when forced."""
        if not self.armed:
            return Result.ACCEPTED
        if self.landed is not LandedState.ON_GROUND and not force:
            return Result.DENIED
        self.armed = False
        self._guided = None
        logger.info("disarmed")
        return Result.ACCEPTED

    def set_mode(self, mode: int, state: RigidState) -> Result:
        """Switch flight mode (an ArduCopter custom_mode number)."""
        try:
            new = Mode(mode)
        except ValueError:
            return Result.DENIED
        if new is Mode.AUTO:
            return Result.DENIED
        if new is self.mode:
            return Result.ACCEPTED
        self.mode = new
        self._hold = state.position
        self._guided = None
        self._rtl_phase = "climb"
        if self.landed in (LandedState.TAKEOFF, LandedState.LANDING):
            self.landed = LandedState.IN_AIR
        logger.info("mode %s", new.name)
        return Result.ACCEPTED

    def takeoff(self, alt_m: float, state: RigidState) -> Result:
        """Climb to `alt_m` [m above home] and hold; armed, GUIDED, on the ground only."""
        if not self.armed or self.mode is not Mode.GUIDED or not math.isfinite(alt_m):
            return Result.DENIED
        if alt_m <= 0.0:
            return Result.DENIED
        if self.landed is not LandedState.ON_GROUND:
            return Result.TEMPORARILY_REJECTED
        self._takeoff_alt = alt_m
        self._hold = (state.x, state.y, alt_m)
        self._guided = None
        self.landed = LandedState.TAKEOFF
        logger.info("take-off to %.1f m", alt_m)
        return Result.ACCEPTED

    def set_guided_target(self, target: Target) -> bool:
        """Follow `target` if armed, airborne and in GUIDED; False if ignored."""
        if not (self.armed and self.mode is Mode.GUIDED and self.flying):
            return False
        if self.landed is LandedState.TAKEOFF:
            self.landed = LandedState.IN_AIR
        self._guided = Target(
            position=target.position, velocity=target.velocity, yaw=target.yaw,
            yaw_rate=target.yaw_rate, max_speed_xy=self._wpnav_speed(),
        )  # fmt: skip
        self._setpoint_t = self._now
        return True

    def update(self, s: RigidState, now: float, dt: float) -> Target | None:
        """Advance the state machine; the autopilot target, or None for motors idle/off."""
        self._now, self._z = now, s.z
        self._update_landed(s, now)
        self._check_battery(s)
        if not self.armed:
            return None
        if self.landed is LandedState.ON_GROUND:
            delay = self.params["DISARM_DELAY"]
            if self.mode is Mode.LAND or (delay > 0 and now - self._armed_at > delay):
                logger.info("disarmed on the ground in %s", self.mode.name)
                self.armed = False
            return None
        return self._mode_target(s, now)

    def _mode_target(self, s: RigidState, now: float) -> Target:
        if self.landed is LandedState.TAKEOFF:
            if s.z >= 0.95 * self._takeoff_alt:
                self.landed = LandedState.IN_AIR
            return Target(position=self._hold)
        if self.mode is Mode.LAND:
            return self._land_target(s, self._hold)
        if self.mode is Mode.RTL:
            return self._rtl_target(s)
        if self.mode is Mode.GUIDED:
            return self._guided_target(s, now)
        if self.mode is Mode.LOITER:
            return Target(position=self._hold)
        return Target(velocity=(0.0, 0.0, 0.0))

    def _guided_target(self, s: RigidState, now: float) -> Target:
        g = self._guided
        if g is None:
            return Target(position=self._hold)
        if g.velocity is not None and now - self._setpoint_t > self.params["GUID_TIMEOUT"]:
            self._hold = g.position if g.position is not None else s.position
            self._guided = None
            logger.info("guided set-points timed out; holding position")
            return Target(position=self._hold)
        return g

    def _rtl_target(self, s: RigidState) -> Target:
        hx, hy, _ = self.home_enu
        alt = max(self.params["RTL_ALT"] / 100.0, self._hold[2])
        if self._rtl_phase == "climb":
            if s.z >= alt - 0.5:
                self._rtl_phase = "return"
            return Target(position=(self._hold[0], self._hold[1], alt))
        if self._rtl_phase == "return":
            if math.hypot(hx - s.x, hy - s.y) < 0.5 and math.hypot(s.vx, s.vy) < 0.5:
                self._rtl_phase = "land"
            return Target(position=(hx, hy, alt), max_speed_xy=self._wpnav_speed())
        return self._land_target(s, (hx, hy, 0.0))

    def _land_target(self, s: RigidState, point: Vec3) -> Target:
        self.landed = LandedState.LANDING
        speed = self.params["LAND_SPEED"] / 100.0
        if s.z > 10.0:
            speed = max(speed, self.params["WPNAV_SPEED_DN"] / 100.0)
        return Target(position=(point[0], point[1], s.z), velocity=(0.0, 0.0, -speed))

    def _update_landed(self, s: RigidState, now: float) -> None:
        if self.landed is LandedState.ON_GROUND or self.landed is LandedState.TAKEOFF:
            return
        still = s.z < GROUND_Z_M and abs(s.vz) < 0.2 and math.hypot(s.vx, s.vy) < 0.3
        if not still:
            self._still_since = None
            return
        if self._still_since is None:
            self._still_since = now
        if now - self._still_since < 0.5:
            return
        self._still_since = None
        self.landed = LandedState.ON_GROUND
        self._guided = None
        logger.info("landed")
        if self.armed and self.mode in (Mode.LAND, Mode.RTL):
            self.armed = False
            logger.info("disarmed after landing")

    def _check_battery(self, s: RigidState) -> None:
        action = int(self.params["BATT_FS_LOW_ACT"])
        low = self.battery.remaining_mah < self.params["BATT_LOW_MAH"]
        if self._battery_fs or not low or not self.armed or action == 0 or not self.flying:
            return
        self._battery_fs = True
        mode = Mode.RTL if action == 2 else Mode.LAND
        logger.warning("battery low (%.0f mAh left): %s", self.battery.remaining_mah, mode.name)
        self.mode, self._rtl_phase, self._guided = mode, "climb", None
        self._hold = s.position
        self.landed = LandedState.IN_AIR

    def _wpnav_speed(self) -> float:
        return self.params["WPNAV_SPEED"] / 100.0
