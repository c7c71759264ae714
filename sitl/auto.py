"""AUTO mode: flies the stored mission item by item, as ArduCopter does.

Navigation commands: NAV_TAKEOFF, NAV_WAYPOINT (param1 hold [s], param2
acceptance radius [m], 0: WPNAV_RADIUS), NAV_LOITER_TIME (param1 [s]),
NAV_LAND and NAV_RETURN_TO_LAUNCH; DO_CHANGE_SPEED and CONDITION_YAW take
effect at once; other DO/CONDITION commands are skipped. A waypoint with
latitude and longitude 0 means "here", an altitude of 0 (above home) keeps
the previous one. Each navigation item reached is reported (MISSION_ITEM_REACHED);
after the last one the vehicle holds where it is ("Mission complete").
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.autopilot import Target, Vec3
from sitl.frames import Home, geodetic_to_enu, wrap_pi, yaw_ned_to_enu
from sitl.mission import MissionItem, MissionStore
from sitl.modes import LandedState, Severity
from sitl.physics import RigidState

if TYPE_CHECKING:
    from sitl.copter import Copter

logger = logging.getLogger(__name__)

M = mavlink2
NAV_COMMANDS = frozenset({
    M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME,
    M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_LOITER_UNLIM,
})  # fmt: skip
_ABSOLUTE = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
_TERRAIN = frozenset({M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})


def item_point(item: MissionItem, origin: Home, home_z: float, default: Vec3) -> Vec3:
    """Where a mission item points [m; ENU]; zero lat/lon or altitude take `default`'s."""
    if item.x == 0 and item.y == 0:
        x, y = default[0], default[1]
    else:
        x, y, _ = geodetic_to_enu(item.x * 1e-7, item.y * 1e-7, origin.alt_m, origin)
    if item.frame in _ABSOLUTE:
        z = item.z - origin.alt_m
    elif item.frame in _TERRAIN:
        z = item.z
    else:
        z = home_z + item.z if item.z != 0.0 else default[2]
    return (x, y, z)


class AutoMission:
    """The mission runner of one vehicle.

    Args:
        store: The vehicle's mission lists.
        origin: Geodetic origin of the shared local frame.
    """

    def __init__(self, store: MissionStore, origin: Home) -> None:
        self.store = store
        self.origin = origin
        self.current = 0
        """Sequence number of the item being flown (0: none yet)."""
        self.reached: list[int] = []
        """Items reached since the link last reported them."""
        self._started = False
        self._complete = False
        self._phase = ""
        self._since = 0.0
        self._dest: Vec3 | None = None
        self._version = -1

    @property
    def items(self) -> list[MissionItem]:
        """The stored mission (item 0 is home)."""
        return self.store.items(M.MAV_MISSION_TYPE_MISSION)

    @property
    def count(self) -> int:
        """Mission items including home."""
        return self.store.count(M.MAV_MISSION_TYPE_MISSION)

    @property
    def state(self) -> int:
        """MISSION_STATE for MISSION_CURRENT."""
        if len(self.items) <= 1:
            return M.MISSION_STATE_NO_MISSION
        if self._complete:
            return M.MISSION_STATE_COMPLETE
        if not self._started:
            return M.MISSION_STATE_NOT_STARTED
        return M.MISSION_STATE_ACTIVE if self._phase else M.MISSION_STATE_PAUSED

    def refusal(self, copter: Copter) -> str | None:
        """Why AUTO cannot start now, or None."""
        if len(self.items) <= 1:
            return "Mode change to AUTO failed: no mission"
        if copter.armed and copter.landed is LandedState.ON_GROUND:
            nxt = self._next_nav(self._resume_index())
            if nxt is None or self.items[nxt].command != M.MAV_CMD_NAV_TAKEOFF:
                return "Auto: Missing Takeoff Cmd"
        return None

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT: fly item `seq` next (restarts it if in AUTO)."""
        if not 0 <= seq < max(len(self.items), 1):
            return False
        self.current, self._complete = max(seq, 1) if len(self.items) > 1 else 0, False
        self._phase = ""
        return True

    def start(self, copter: Copter) -> None:
        """AUTO entered: resume the mission (from the start once it was complete)."""
        self.current = self._resume_index()
        self._started, self._complete = True, False
        self._begin(copter)

    def wants_takeoff(self, copter: Copter) -> bool:
        """True while AUTO is about to take off (the landed auto-disarm must wait)."""
        return self._phase == "takeoff"

    def takeoff_done(self, copter: Copter) -> None:
        """The copter finished a take-off item's climb."""
        if self._phase == "takeoff":
            self._reach(copter)

    def touched_down(self, copter: Copter) -> None:
        """The copter landed in AUTO: a land or RTL item is done."""
        if self._phase in ("land", "rtl"):
            self._reach(copter)

    def target(self, copter: Copter, s: RigidState, now: float) -> Target | None:
        """This step's target in AUTO; None keeps the motors idle on the ground."""
        if self._version != self.store.version:
            self._version = self.store.version
            if self.current >= len(self.items):
                self._finish(copter)
        if not self._phase:
            self._begin(copter)
        phase = self._phase
        if copter.landed is LandedState.ON_GROUND and phase != "takeoff":
            return None
        if phase == "takeoff":
            if copter.landed is LandedState.ON_GROUND and copter.armed:
                copter.start_takeoff(self._takeoff_alt(copter))
            return None if copter.landed is LandedState.ON_GROUND else Target(position=self._dest)
        if phase == "climb":
            assert self._dest is not None
            if s.z >= self._dest[2] - 0.3:
                self._reach(copter)
            return Target(position=self._dest)
        if phase in ("go", "hold"):
            return self._waypoint(copter, s, now)
        if phase == "land":
            return copter.land_target(s, self._dest or s.position)
        if phase == "rtl":
            return copter.rtl_target(s, now)
        return Target(position=self._dest or copter.stopping_point(s))

    # --- items ---------------------------------------------------------------------

    def _resume_index(self) -> int:
        if self._complete or self.current < 1 or self.current >= len(self.items):
            return 1
        return self.current

    def _next_nav(self, start: int) -> int | None:
        for i in range(start, len(self.items)):
            if self.items[i].command in NAV_COMMANDS:
                return i
        return None

    def _begin(self, copter: Copter) -> None:
        """Run DO commands from `current` up to the next navigation item, then start it."""
        items, s = self.items, copter.state
        while 1 <= self.current < len(items):
            item = items[self.current]
            if item.command in NAV_COMMANDS:
                break
            self._do(copter, item)
            self.current += 1
        if not 1 <= self.current < len(items):
            self._finish(copter)
            return
        item = items[self.current]
        here = self._dest or s.position
        home_z = copter.home_enu[2]
        self._dest = item_point(item, self.origin, home_z, here)
        if item.command == M.MAV_CMD_NAV_TAKEOFF:
            self._dest = (s.x, s.y, max(self._dest[2], s.z))
            self._phase = "takeoff" if copter.landed is LandedState.ON_GROUND else "climb"
        elif item.command == M.MAV_CMD_NAV_LAND:
            self._phase = "land"
        elif item.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            copter.restart_rtl()
            self._phase = "rtl"
        elif item.command == M.MAV_CMD_NAV_LOITER_UNLIM:
            self._phase = "loiter"
        else:
            self._phase = "go"
        logger.info("mission item %d (command %d)", self.current, item.command)

    def _takeoff_alt(self, copter: Copter) -> float:
        assert self._dest is not None
        return max(self._dest[2] - copter.home_enu[2], 1.0)

    def _waypoint(self, copter: Copter, s: RigidState, now: float) -> Target:
        item, dest = self.items[self.current], self._dest
        assert dest is not None
        if self._phase == "go":
            radius = item.param2 if item.command == M.MAV_CMD_NAV_WAYPOINT else 0.0
            radius = radius if radius > 0.0 else copter.params["WPNAV_RADIUS"] / 100.0
            if math.dist(s.position, dest) <= radius:
                self.reached.append(self.current)
                self._phase, self._since = "hold", now
        if self._phase == "hold" and now - self._since >= max(item.param1, 0.0):
            self._advance(copter)
            return self.target(copter, s, now) or Target(position=dest)
        return Target(position=dest, max_speed_xy=copter.wp_speed(),
                      max_accel_xy=copter.wp_accel())

    def _do(self, copter: Copter, item: MissionItem) -> None:
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED and item.param2 > 0:
            copter.speed_xy = item.param2
        elif item.command == M.MAV_CMD_CONDITION_YAW:
            copter.yaw_target = wrap_pi(yaw_ned_to_enu(math.radians(item.param1)))

    def _reach(self, copter: Copter) -> None:
        self.reached.append(self.current)
        self._advance(copter)

    def _advance(self, copter: Copter) -> None:
        self.current += 1
        self._phase = ""
        self._begin(copter)

    def _finish(self, copter: Copter) -> None:
        if not self._complete:
            copter.say(Severity.INFO, "Mission complete")
        self._complete = True
        self.current = max(len(self.items) - 1, 0)
        self._phase = "loiter"
        self._dest = copter.stopping_point(copter.state)
