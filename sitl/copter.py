"""ArduCopter emulation: modes, arming, home, take-off, landing and RTL.

The state machine of one vehicle, independent of sockets and of MAVLink
encoding: the link layer turns messages into calls here, and every control
step `Copter.update` turns the state into a `Target` for the autopilot.
Positions are in the simulator's ENU frame [m], ground reference point, with
z = 0 on the ground. Times are sim time [s]. Events a ground station should
hear about (armed, took off, failsafes, refusals) are queued in `texts` as
(severity, text) pairs for STATUSTEXT.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import TYPE_CHECKING

from sitl.autopilot import Target, Vec3
from sitl.battery import Battery
from sitl.modes import ARMABLE_MODES, LandedState, Mode, Result, Severity
from sitl.params import ParamTable
from sitl.physics import Contact, RigidState
from sitl.rally import rtl_destination
from sitl.smartrtl import SmartPath

if TYPE_CHECKING:
    from sitl.auto import AutoMission
    from sitl.failsafe import Failsafes

logger = logging.getLogger(__name__)

__all__ = ["Copter", "LandedState", "Mode", "Result", "Severity"]

GROUND_Z_M = 0.08
"""Height (world z, the ground is flat at 0) below which a slow vehicle is on the ground [m]."""
AIRBORNE_Z_M = 0.3
"""Height above the take-off point at which a take-off counts as airborne [m]."""
BOOT_S = 1.0
"""Sim time the vehicle spends initialising; arming is refused until then [s]."""
TAKEOFF_MODES = frozenset({Mode.GUIDED, Mode.LOITER, Mode.POSHOLD, Mode.ALT_HOLD})
"""Modes with a MAVLink take-off (ArduCopter's `has_user_takeoff`)."""
FAILSAFE_PERIOD_S = 0.05
"""The failsafe checks run at 20 Hz of sim time, not every control step: ArduCopter runs its
GCS and fence checks at 3 Hz and its battery check at 10 Hz, and at 240 Hz the checks were
over half of the state machine's time."""
LANDING_MODES = frozenset({Mode.LAND, Mode.RTL, Mode.SMART_RTL, Mode.AUTO})
"""Modes whose landing detector disarms at touch-down."""
CRASH_TILT_RAD = math.radians(60.0)
CRASH_S = 2.0
"""Tilted past CRASH_TILT_RAD for CRASH_S while armed and airborne: a crash (ArduCopter's check)."""
_UPRIGHT_R22 = math.cos(CRASH_TILT_RAD) + 1e-9
"""Body z's world z component above which the tilt is surely below CRASH_TILT_RAD."""
CRASH_TOUCHDOWN_MPS = 3.0
"""Touching the ground faster than this while armed is a crash [m/s]: above any descent the
autopilot flies (LAND_SPEED, WPNAV_SPEED_DN up to the airframe's limit), reached by a fall
from half a metre."""


class Copter:
    """Flight state of one vehicle.

    Args:
        params: The vehicle's parameter table (ArduCopter units).
        battery: The vehicle's battery.
        home_enu: Initial home, where RTL returns until arming resets it [m; ENU].
        decel_mps2: Horizontal deceleration used to place stopping points [m/s^2].
    """

    def __init__(
        self, params: ParamTable, battery: Battery, home_enu: Vec3, decel_mps2: float = 3.0
    ) -> None:
        self.params = params
        self.battery = battery
        self.home_enu = home_enu
        self.decel_mps2 = decel_mps2
        self.mode = Mode.STABILIZE
        self.armed = False
        self.landed = LandedState.ON_GROUND
        self.crashed = False
        self.crashes = 0
        self.texts: list[tuple[Severity, str]] = []
        self.speed_xy: float | None = None
        """Horizontal speed set by DO_CHANGE_SPEED for this mode [m/s]; None: WPNAV_SPEED."""
        self.yaw_target: float | None = None
        """Heading held by CONDITION_YAW [rad; ENU], None: keep the present heading."""
        self.state = RigidState()
        self.auto: AutoMission | None = None
        """The AUTO mission runner (set by the vehicle)."""
        self.failsafe: Failsafes | None = None
        """The failsafe monitor (set by the vehicle)."""
        self.rally_points: list[Vec3] = []
        """Uploaded rally points (east, north, height above home) [m], for RTL."""
        self._rtl_dest: Vec3 | None = None
        """Where the present RTL returns [m; ENU]; None: chosen when it starts."""
        self.smart_path = SmartPath()
        """The way back SmartRTL retraces, recorded from arming."""
        self._srtl_dest: Vec3 | None = None
        self._srtl_phase = "follow"
        self._hold: Vec3 = home_enu
        self._guided: Target | None = None
        self._guided_at = 0.0
        self._takeoff_alt = 0.0
        self._takeoff_from = 0.0
        self._takeoff_at = 0.0
        self._rtl_phase = "climb"
        self._rtl_loiter_since: float | None = None
        self._still_since: float | None = None
        self._ground_since = 0.0
        self._tilted_since: float | None = None
        self._now = 0.0
        self._failsafe_at = 0.0
        self.failsafe_period_s = FAILSAFE_PERIOD_S
        """Sim seconds between failsafe checks (0: every control step)."""

    # --- reports -------------------------------------------------------------------

    def say(self, severity: Severity, text: str) -> None:
        """Queue a STATUSTEXT for the ground stations (and log it)."""
        self.texts.append((severity, text))
        logger.info("%s", text)

    @property
    def booting(self) -> bool:
        """True while the vehicle is still initialising."""
        return self._now < BOOT_S

    @property
    def flying(self) -> bool:
        """True once the vehicle has left the ground."""
        return self.landed in (LandedState.IN_AIR, LandedState.LANDING) or (
            self.landed is LandedState.TAKEOFF and self.state.z > self._takeoff_from + AIRBORNE_Z_M
        )

    @property
    def guided_target(self) -> Target | None:
        """The guided set-point being flown, None if there is none."""
        return self._guided if self.mode is Mode.GUIDED else None

    @property
    def height_m(self) -> float:
        """Height above home [m]."""
        return self.state.z - self.home_enu[2]

    def prearm_failure(self) -> str | None:
        """Why arming would be refused now, or None if it would succeed."""
        if self.booting:
            return "PreArm: Initialising"
        if self.crashed:
            return "PreArm: Crashed; disarm to reset"
        if self.failsafe is not None:
            reason = self.failsafe.prearm_failure(self)
            if reason is not None:
                return reason
        if self.mode not in ARMABLE_MODES:
            return "Arm: Mode not armable"
        return None

    # --- commands ------------------------------------------------------------------

    def arm(self, force: bool = False) -> Result:
        """Arm the motors; checks as ArduCopter unless `force`; home is set here."""
        if self.armed:
            return Result.ACCEPTED
        if not force:
            if self.landed is not LandedState.ON_GROUND:
                return self._refuse("Arm: Vehicle is flying")
            reason = self.prearm_failure()
            if reason is not None:
                if self.booting:
                    self.say(Severity.CRITICAL, reason)
                    return Result.TEMPORARILY_REJECTED
                return self._refuse(reason)
        self.armed, self.crashed = True, False
        self._ground_since = self._now
        self.home_enu = self.state.position
        p = self.params
        self.smart_path.start(self.home_enu, p["SRTL_ACCURACY"], round(p["SRTL_POINTS"]),
                              self._now)  # fmt: skip
        self.say(Severity.INFO, "Arming motors")
        return Result.ACCEPTED

    def disarm(self, force: bool = False) -> Result:
        """Stop the motors; in the air only when forced."""
        if not self.armed:
            return Result.ACCEPTED
        if self.landed is not LandedState.ON_GROUND and not force:
            return self._refuse("Disarm: vehicle is flying")
        self._disarm("Disarming motors")
        return Result.ACCEPTED

    def set_mode(self, mode: int, reason: str = "") -> Result:
        """Switch flight mode (an ArduCopter custom_mode number)."""
        try:
            new = Mode(mode)
        except ValueError:
            return self._refuse(f"Mode change to {mode} failed: no such mode")
        if new is self.mode:
            return Result.ACCEPTED
        if new is Mode.AUTO and not self._auto_can_start():
            return Result.FAILED
        if new is Mode.SMART_RTL and not (self.armed and self.flying and self.smart_path.active):
            return self._refuse("Mode change to SMART_RTL failed: no SmartRTL path")
        self._enter(new)
        logger.info("mode %s%s", new.name, f" ({reason})" if reason else "")
        return Result.ACCEPTED

    def takeoff(self, alt_m: float) -> Result:
        """Climb to `alt_m` [m above home] and hold; 0 climbs to PILOT_TKOFF_ALT."""
        if not math.isfinite(alt_m) or alt_m < 0.0:
            return self._refuse(f"Takeoff: bad altitude {alt_m}")
        if alt_m == 0.0:
            alt_m = self.params["PILOT_TKOFF_ALT"] / 100.0
        if not self.armed:
            return self._refuse("Takeoff: not armed")
        if self.mode not in TAKEOFF_MODES:
            return self._refuse(f"Takeoff: not supported in {self.mode.name}")
        if self.landed is not LandedState.ON_GROUND or alt_m <= self.height_m:
            return self._refuse("Takeoff: already flying")
        self.start_takeoff(alt_m)
        return Result.ACCEPTED

    def start_takeoff(self, alt_m: float) -> None:
        """Begin a vertical climb to `alt_m` above home (commands and AUTO)."""
        self._takeoff_alt = alt_m
        self._takeoff_from = self.state.z
        self._takeoff_at = self._now
        self._hold = (self.state.x, self.state.y, self.home_enu[2] + alt_m)
        self._guided = None
        self.landed = LandedState.TAKEOFF
        logger.info("take-off to %.1f m", alt_m)

    def set_guided_target(self, target: Target) -> bool:
        """Follow `target` if armed, airborne and in GUIDED; False if ignored."""
        if not (self.armed and self.mode is Mode.GUIDED and self.flying):
            return False
        if self.landed is LandedState.TAKEOFF:
            self.landed = LandedState.IN_AIR
        yaw = target.yaw if target.yaw is not None or target.yaw_rate is not None else None
        self._guided = Target(
            position=target.position, velocity=target.velocity,
            yaw=yaw if yaw is not None else self.yaw_target, yaw_rate=target.yaw_rate,
            max_speed_xy=self.wp_speed(), max_accel_xy=self.wp_accel(),
        )  # fmt: skip
        self._guided_at = self._now
        return True

    def goto(self, position: Vec3, yaw: float | None = None) -> bool:
        """Fly to `position` [m; ENU] in GUIDED (DO_REPOSITION, guided MISSION_ITEM)."""
        if yaw is not None:
            self.yaw_target = yaw
        return self.set_guided_target(Target(position=position, yaw=yaw))

    def set_home(self, home_enu: Vec3) -> None:
        """Move home, where RTL returns and altitudes are measured from [m; ENU]."""
        self.home_enu = home_enu
        logger.info("home set to (%.1f, %.1f, %.1f)", *home_enu)

    def wp_speed(self) -> float:
        """Horizontal navigation speed [m/s]: DO_CHANGE_SPEED's, else WPNAV_SPEED."""
        base = self.params["WPNAV_SPEED"] / 100.0
        return base if self.speed_xy is None else self.speed_xy

    def wp_accel(self) -> float:
        """Horizontal acceleration of GUIDED, AUTO and RTL flight [m/s^2]: WPNAV_ACCEL."""
        return self.params["WPNAV_ACCEL"] / 100.0

    def set_yaw(self, yaw_enu: float) -> None:
        """Hold heading `yaw_enu` [rad; ENU] in GUIDED and AUTO (CONDITION_YAW)."""
        self.yaw_target = yaw_enu
        if self._guided is not None:
            g = self._guided
            self._guided = replace(g, yaw=yaw_enu, yaw_rate=None)

    # --- the control step ----------------------------------------------------------

    def update(self, s: RigidState, now: float, dt: float) -> Target | None:
        """Advance the state machine; the autopilot target, or None for motors idle/off."""
        self._now, self.state = now, s
        self._update_landed(s, now)
        self._check_crash(s, now)
        if self.failsafe is not None and now >= self._failsafe_at:
            self._failsafe_at = now + self.failsafe_period_s
            self.failsafe.update(self, now)
        if not self.armed:
            return None
        path = self.smart_path
        if path.active and now >= path.next_save_s and self.mode is not Mode.SMART_RTL:
            if self.flying:
                failed = path.sample(s.position, now)
                if failed is not None:
                    self.say(Severity.WARNING, failed)
        if self.landed is LandedState.ON_GROUND:
            self._auto_disarm(now)
            if self.mode is Mode.AUTO and self.auto is not None and self.armed:
                return self.auto.target(self, s, now)
            return None
        target = self._mode_target(s, now)
        if target is None:
            return None
        if target.yaw is None and target.yaw_rate is None and self.yaw_target is not None:
            if self.mode in (Mode.GUIDED, Mode.AUTO):
                target = Target(target.position, target.velocity, self.yaw_target, None,
                                target.max_speed_xy, target.max_accel_xy)  # fmt: skip
        return target

    def _mode_target(self, s: RigidState, now: float) -> Target | None:
        if self.landed is LandedState.TAKEOFF:
            if s.z >= self._hold[2] - 0.05 * self._takeoff_alt:
                self.landed = LandedState.IN_AIR
                self.say(Severity.INFO, f"Took off to {self._takeoff_alt:.1f} m")
                if self.mode is Mode.AUTO and self.auto is not None:
                    self.auto.takeoff_done(self)
                return Target(position=self._hold)
            return self._climb_target(now)
        if self.mode is Mode.LAND:
            return self.land_target(s, self._hold)
        if self.mode is Mode.RTL:
            return self.rtl_target(s, now)
        if self.mode is Mode.SMART_RTL:
            return self._smart_rtl_target(s)
        if self.mode is Mode.GUIDED:
            return self._guided_target(s, now)
        if self.mode is Mode.AUTO and self.auto is not None:
            return self.auto.target(self, s, now)
        if self.mode in (Mode.LOITER, Mode.POSHOLD, Mode.BRAKE):
            return Target(position=self._hold)
        return Target(velocity=(0.0, 0.0, 0.0))

    def _climb_target(self, now: float) -> Target:
        """A take-off climb at WPNAV_SPEED_UP: a rising set-point with its speed as feed-forward."""
        up = self.params["WPNAV_SPEED_UP"] / 100.0
        z = min(self._hold[2], self._takeoff_from + up * (now - self._takeoff_at))
        vz = up if z < self._hold[2] else 0.0
        return Target(position=(self._hold[0], self._hold[1], z), velocity=(0.0, 0.0, vz))

    def _guided_target(self, s: RigidState, now: float) -> Target:
        g = self._guided
        if g is None:
            return Target(position=self._hold)
        if g.velocity is not None and now - self._guided_at > self.params["GUID_TIMEOUT"]:
            self._hold = g.position if g.position is not None else self.stopping_point(s)
            self._guided = None
            logger.info("guided velocity set-point timed out; stopping")
            return Target(position=self._hold)
        return g

    def restart_rtl(self) -> None:
        """Start an RTL from here (RTL mode, or an RTL item in AUTO)."""
        self._hold = self.state.position
        self._rtl_phase = "climb"
        self._rtl_dest = None

    def rtl_destination(self) -> Vec3:
        """Where an RTL from here returns: the nearest rally point or home [m; ENU]."""
        p = self.params
        return rtl_destination(self.state.position, self.home_enu, self.rally_points,
                               p["RALLY_LIMIT_KM"], p["RALLY_INCL_HOME"] >= 0.5)  # fmt: skip

    def rtl_target(self, s: RigidState, now: float) -> Target:
        """RTL: climb to RTL_ALT, return home or to a rally point, loiter RTL_LOIT_TIME, land."""
        if self._rtl_dest is None:
            self._rtl_dest = self.rtl_destination()
        hx, hy, dz = self._rtl_dest
        hz = self.home_enu[2]
        alt = hz + max(self.params["RTL_ALT"] / 100.0, self._hold[2] - hz, dz - hz)
        speed = self.wp_speed()
        if self._rtl_phase == "climb":
            if s.z >= alt - 0.5:
                self._rtl_phase = "return"
            return Target(position=(self._hold[0], self._hold[1], alt))
        if self._rtl_phase == "return":
            if math.hypot(hx - s.x, hy - s.y) < 0.5 and math.hypot(s.vx, s.vy) < 0.5:
                self._rtl_phase, self._rtl_loiter_since = "loiter", now
            return Target(position=(hx, hy, alt), max_speed_xy=speed,
                          max_accel_xy=self.wp_accel())
        if self._rtl_phase == "loiter":
            assert self._rtl_loiter_since is not None
            if now - self._rtl_loiter_since >= self.params["RTL_LOIT_TIME"] / 1000.0:
                self._rtl_phase = "land"
            return Target(position=(hx, hy, alt))
        return self.land_target(s, (hx, hy, hz))

    def _smart_rtl_target(self, s: RigidState) -> Target:
        """SmartRTL: fly the recorded path back, latest point first; 2 m over home, land."""
        if self._srtl_phase == "land":
            assert self._srtl_dest is not None
            return self.land_target(s, self._srtl_dest)
        dest = self._srtl_dest
        if self._srtl_phase == "follow" and (
            dest is None or math.dist(s.position, dest) <= self.params["WPNAV_RADIUS"] / 100.0
        ):
            path = self.smart_path
            dest = path.pop()
            if dest is None or not path.points:  # that was home: on to 2 m above it
                hx, hy, hz = self.home_enu if dest is None else dest
                dest, self._srtl_phase = (hx, hy, hz + 2.0), "preland"
            self._srtl_dest = dest
        assert dest is not None
        if self._srtl_phase == "preland" and (
            math.hypot(dest[0] - s.x, dest[1] - s.y) < 0.5 and abs(dest[2] - s.z) < 0.5
            and math.hypot(s.vx, s.vy) < 0.5
        ):  # fmt: skip
            self._srtl_phase = "land"
        return Target(position=dest, max_speed_xy=self.wp_speed(), max_accel_xy=self.wp_accel())

    def land_target(self, s: RigidState, point: Vec3) -> Target:
        """Descend over `point` at LAND_SPEED (WPNAV_SPEED_DN above LAND_ALT_LOW)."""
        self.landed = LandedState.LANDING
        speed = self.params["LAND_SPEED"] / 100.0
        if s.z - self.home_enu[2] > self.params["LAND_ALT_LOW"] / 100.0:
            speed = max(speed, self.params["WPNAV_SPEED_DN"] / 100.0)
        return Target(position=(point[0], point[1], s.z), velocity=(0.0, 0.0, -speed))

    def stopping_point(self, s: RigidState) -> Vec3:
        """Where braking at WPNAV_ACCEL (at most `decel_mps2`) from here ends [m; ENU]."""
        speed = math.hypot(s.vx, s.vy)
        decel = min(self.params["WPNAV_ACCEL"] / 100.0, self.decel_mps2)
        k = speed / (2.0 * decel)
        return (s.x + s.vx * k, s.y + s.vy * k, s.z)

    # --- internals ---------------------------------------------------------------

    def _enter(self, new: Mode) -> None:
        left = self._srtl_dest
        if self.mode is Mode.SMART_RTL and self._srtl_phase == "follow" and left is not None:
            self.smart_path.points.append(left)  # not reached yet: back on the path
        self._srtl_dest, self._srtl_phase = None, "follow"
        self.mode = new
        self._hold = self.stopping_point(self.state) if self.flying else self.state.position
        self._guided = None
        self.speed_xy = None
        self.yaw_target = None
        self._rtl_phase = "climb"
        self._rtl_dest = None
        if self.landed in (LandedState.TAKEOFF, LandedState.LANDING):
            self.landed = LandedState.IN_AIR if self.flying else LandedState.ON_GROUND
        if new is Mode.AUTO and self.auto is not None:
            self.auto.start(self)

    def _auto_can_start(self) -> bool:
        if self.auto is None:
            self.say(Severity.WARNING, "Mode change to AUTO failed: no mission")
            return False
        reason = self.auto.refusal(self)
        if reason is not None:
            self.say(Severity.WARNING, reason)
            return False
        return True

    def _refuse(self, text: str) -> Result:
        self.say(Severity.WARNING, text)
        return Result.FAILED

    def _disarm(self, text: str) -> None:
        self.armed = False
        self._guided = None
        self.say(Severity.INFO, text)

    def _auto_disarm(self, now: float) -> None:
        if self.mode in LANDING_MODES and self.mode is not Mode.AUTO:  # they disarm at once
            self._disarm("Disarming motors (landed)")
            return
        delay = self.params["DISARM_DELAY"]
        if self.mode is Mode.AUTO and self.auto is not None and self.auto.wants_takeoff(self):
            return
        if delay > 0 and now - self._ground_since > delay:
            self._disarm("Disarming motors (landed)")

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
        self._ground_since = now
        self.say(Severity.INFO, "Landed")
        if self.mode is Mode.AUTO and self.auto is not None:
            self.auto.touched_down(self)
        if self.armed and self.mode in LANDING_MODES:
            self._disarm("Disarming motors (landed)")

    def contact(self, contact: Contact) -> None:
        """A contact PyBullet found: any with another vehicle, or the ground touched faster
        than CRASH_TOUCHDOWN_MPS, is a crash of an armed vehicle (unless FS_CRASH_CHECK is 0,
        which turns every crash check off, as in ArduCopter)."""
        if not self.armed or self.params["FS_CRASH_CHECK"] < 0.5:
            return
        if contact.other is not None:
            self._crash(f"collision at {contact.speed_mps:.1f} m/s")
        elif contact.speed_mps > CRASH_TOUCHDOWN_MPS:
            self._crash(f"hit the ground at {contact.speed_mps:.1f} m/s")

    def _check_crash(self, s: RigidState, now: float) -> None:
        if not self.armed or self.landed is LandedState.ON_GROUND or s.rot[8] > _UPRIGHT_R22:
            self._tilted_since = None  # the acos below is only needed near the crash tilt
            return
        tilt = math.acos(max(-1.0, min(1.0, s.rot[8])))
        if tilt < CRASH_TILT_RAD or self.params["FS_CRASH_CHECK"] < 0.5:
            self._tilted_since = None
            return
        if self._tilted_since is None:
            self._tilted_since = now
        if now - self._tilted_since >= CRASH_S:
            self._crash(f"tilt {math.degrees(tilt):.0f} deg")

    def _crash(self, why: str) -> None:
        """Disarm, count and announce a crash (ArduCopter's "Crash: Disarming")."""
        self._tilted_since = None
        self.crashed = True
        self.crashes += 1
        self.landed = LandedState.ON_GROUND
        self.texts.append((Severity.EMERGENCY, "Crash: Disarming"))
        logger.warning("crash detected (%s): disarming", why)
        self._disarm(f"Disarming motors (crash: {why})")
