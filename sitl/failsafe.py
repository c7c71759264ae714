"""ArduCopter's failsafes: ground station lost, battery low or critical, geofence breach.

Each check runs every control step from `Copter.update`. As in ArduCopter:

* GCS: only heartbeats from SYSID_MYGCS count; once one has been seen, an armed
  vehicle that hears none for FS_GCS_TIMEOUT takes FS_GCS_ENABLE's action
  (disarms instead if it is on the ground). Heartbeats coming back clear it.
* Battery: voltage below BATT_LOW_VOLT (or BATT_CRT_VOLT) for BATT_LOW_TIMER, or
  remaining capacity below BATT_LOW_MAH (BATT_CRT_MAH), raises the level;
  levels never fall back. The action is BATT_FS_LOW_ACT / BATT_FS_CRT_ACT
  (0: warn only); while any level holds, arming is refused.
* Fence: with FENCE_ENABLE, leaving the cylinder of FENCE_RADIUS around home,
  climbing above FENCE_ALT_MAX or crossing an uploaded polygon or circle fence
  (as FENCE_TYPE selects) takes FENCE_ACTION.

An active failsafe makes the heartbeat's system status CRITICAL (a critical
battery EMERGENCY) and is announced by STATUSTEXT.
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.geofence import Shape, breached
from sitl.modes import LandedState, Mode, Result, Severity

if TYPE_CHECKING:
    from sitl.copter import Copter

logger = logging.getLogger(__name__)

FENCE_ALT_MAX_BIT = mavlink2.FENCE_TYPE_ALT_MAX
FENCE_CIRCLE_BIT = mavlink2.FENCE_TYPE_CIRCLE
FENCE_POLYGON_BIT = mavlink2.FENCE_TYPE_POLYGON
LOW, CRITICAL = 1, 2
"""Battery failsafe levels (0: none)."""

GCS_ACTIONS = {1: Mode.RTL, 2: Mode.RTL, 3: Mode.SMART_RTL, 4: Mode.SMART_RTL, 5: Mode.LAND,
               6: Mode.RTL, 7: Mode.BRAKE}  # fmt: skip
"""FS_GCS_ENABLE -> mode (2: RTL, but an AUTO mission carries on)."""
BATTERY_ACTIONS: dict[int, Mode | None] = {
    1: Mode.LAND, 2: Mode.RTL, 3: Mode.SMART_RTL, 4: Mode.SMART_RTL, 5: None, 6: Mode.RTL,
    7: Mode.BRAKE,
}  # fmt: skip
"""BATT_FS_LOW_ACT / BATT_FS_CRT_ACT -> mode (5, terminate: stop the motors)."""
FALLBACKS = {3: Mode.RTL, 4: Mode.LAND}
"""Both failsafes' "SmartRTL or RTL" (3) and "SmartRTL or Land" (4): the mode taken when
SmartRTL is refused (no path)."""
FENCE_ACTIONS = {1: Mode.RTL, 2: Mode.LAND, 3: Mode.SMART_RTL, 4: Mode.BRAKE, 5: Mode.SMART_RTL}
"""FENCE_ACTION -> mode (0: report only)."""
FENCE_FALLBACKS = {3: Mode.RTL, 5: Mode.LAND}
"""FENCE_ACTION's "SmartRTL or RTL" (3) and "SmartRTL or Land" (5)."""


class Failsafes:
    """Failsafe state of one vehicle; `Copter.update` calls `update` every step."""

    def __init__(self) -> None:
        self.gcs_seen_at: float | None = None
        """Sim time of the last heartbeat from SYSID_MYGCS [s]; None: never seen."""
        self.gcs = False
        self.battery_level = 0
        self.fence_breached = False
        self.fence_enabled: bool | None = None
        """Set by DO_FENCE_ENABLE; None: follow FENCE_ENABLE."""
        self.fence_shapes: list[Shape] = []
        """Uploaded inclusion/exclusion fences, checked when FENCE_TYPE has the polygon bit."""
        self._low_since: float | None = None
        self._crt_since: float | None = None
        self._now = 0.0

    @property
    def any_active(self) -> bool:
        """True while any failsafe holds (heartbeat CRITICAL)."""
        return self.gcs or self.battery_level > 0 or self.fence_breached

    @property
    def emergency(self) -> bool:
        """True on a critical battery (heartbeat EMERGENCY)."""
        return self.battery_level >= CRITICAL

    @property
    def fence_configured(self) -> bool:
        """Always true: a cylinder and an altitude limit exist as parameters."""
        return True

    def heartbeat(self, sysid: int, my_gcs: float, now: float) -> None:
        """A HEARTBEAT from system `sysid` arrived at sim time `now` [s]."""
        if sysid == round(my_gcs):
            self.gcs_seen_at = now

    def prearm_failure(self, copter: Copter) -> str | None:
        """Why a failsafe forbids arming, or None."""
        if self.battery_level:
            return "PreArm: Battery failsafe"
        if self._fence_on(copter) and self._breach(copter) is not None:
            return "PreArm: Fence: vehicle outside fence"
        return None

    def update(self, copter: Copter, now: float) -> None:
        """Run every check once."""
        self._now = now
        self._check_gcs(copter, now)
        self._check_battery(copter, now)
        self._check_fence(copter)

    def _fence_on(self, copter: Copter) -> bool:
        if self.fence_enabled is not None:
            return self.fence_enabled
        return copter.params["FENCE_ENABLE"] >= 0.5

    # --- ground station --------------------------------------------------------

    def _check_gcs(self, copter: Copter, now: float) -> None:
        action = round(copter.params["FS_GCS_ENABLE"])
        if self.gcs_seen_at is None or (action == 0 and not self.gcs):
            return
        lost = now - self.gcs_seen_at > copter.params["FS_GCS_TIMEOUT"]
        if not lost:
            if self.gcs:
                self.gcs = False
                copter.say(Severity.INFO, "GCS Failsafe Cleared")
            return
        if self.gcs or not copter.armed:
            return
        self.gcs = True
        copter.say(Severity.CRITICAL, "GCS Failsafe")
        if action == 2 and copter.mode is Mode.AUTO:
            return
        self._act(copter, GCS_ACTIONS.get(action, Mode.RTL), "GCS failsafe", FALLBACKS.get(action))

    # --- battery ------------------------------------------------------------------

    def _check_battery(self, copter: Copter, now: float) -> None:
        if self.battery_level >= CRITICAL:
            return
        p, b = copter.params, copter.battery
        timer = p["BATT_LOW_TIMER"]
        volts, used = b.voltage_v, b.consumed_mah
        capacity = p["BATT_CAPACITY"]
        crt = self._below(p["BATT_CRT_VOLT"], volts, "_crt_since", now, timer) or (
            p["BATT_CRT_MAH"] > 0 and capacity - used < p["BATT_CRT_MAH"]
        )
        low = self._below(p["BATT_LOW_VOLT"], volts, "_low_since", now, timer) or (
            p["BATT_LOW_MAH"] > 0 and capacity - used < p["BATT_LOW_MAH"]
        )
        level = CRITICAL if crt else LOW if low else 0
        if level <= self.battery_level:
            return
        self.battery_level = level
        name = "critical" if level == CRITICAL else "low"
        copter.say(Severity.CRITICAL, f"Battery 1 is {name} {volts:.2f}V used {used:.0f} mAh")
        action = round(p["BATT_FS_CRT_ACT"] if level == CRITICAL else p["BATT_FS_LOW_ACT"])
        if action and copter.armed:
            self._act(copter, BATTERY_ACTIONS.get(action, Mode.RTL), f"battery {name}",
                      FALLBACKS.get(action))  # fmt: skip

    def _below(self, limit: float, volts: float, attr: str, now: float, timer: float) -> bool:
        if limit <= 0 or volts >= limit:
            setattr(self, attr, None)
            return False
        since = getattr(self, attr)
        if since is None:
            setattr(self, attr, now)
            return timer <= 0
        return now - since >= timer

    # --- fence --------------------------------------------------------------------

    def _breach(self, copter: Copter) -> str | None:
        p, s = copter.params, copter.state
        kinds = round(p["FENCE_TYPE"])
        hx, hy, hz = copter.home_enu
        if kinds & FENCE_ALT_MAX_BIT and s.z - hz > p["FENCE_ALT_MAX"]:
            return "altitude"
        if kinds & FENCE_CIRCLE_BIT and math.hypot(s.x - hx, s.y - hy) > p["FENCE_RADIUS"]:
            return "circle"
        if kinds & FENCE_POLYGON_BIT and breached(self.fence_shapes, (s.x, s.y)):
            return "polygon"
        return None

    def _check_fence(self, copter: Copter) -> None:
        if not self._fence_on(copter) or not copter.armed:
            if self.fence_breached and not copter.armed:
                self.fence_breached = False
            return
        breach = self._breach(copter)
        if breach is None:
            if self.fence_breached and copter.mode is not Mode.RTL:
                self.fence_breached = False
            return
        if self.fence_breached:
            return
        self.fence_breached = True
        copter.say(Severity.CRITICAL, f"Fence Breached: {breach}")
        action = round(copter.params["FENCE_ACTION"])
        if action:
            self._act(copter, FENCE_ACTIONS.get(action, Mode.RTL), "fence breach",
                      FENCE_FALLBACKS.get(action))  # fmt: skip

    # --- actions ------------------------------------------------------------------

    def _act(
        self, copter: Copter, mode: Mode | None, why: str, fallback: Mode | None = None
    ) -> None:
        """Switch to `mode` (None: stop the motors), or to `fallback` if `mode` is refused; on
        the ground, just disarm."""
        if copter.landed is LandedState.ON_GROUND or mode is None:
            copter.disarm(force=True)
            return
        if copter.mode is Mode.LAND and mode is not Mode.LAND:
            return
        if copter.mode is not mode:
            if copter.set_mode(mode, why) is not Result.ACCEPTED and fallback is not None:
                mode = fallback
                copter.set_mode(mode, why)
        logger.warning("%s: %s", why, mode.name)
