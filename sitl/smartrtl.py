"""The path SmartRTL retraces: ArduCopter's AP_SmartRTL, kept clean as it is recorded.

From arming, while the vehicle flies in any other mode, its position is
sampled at SAVE_HZ (ArduCopter's rate) and kept as a point once it is
SRTL_ACCURACY from the last kept one. A new point that comes back within
SRTL_ACCURACY of an older one closes a loop, and the loop is cut, so the way
home never flies it again (ArduCopter prunes loops in the background; here it
is done as each point arrives, one pass over at most SRTL_POINTS points).
When the path is full it is deactivated, as ArduCopter does, and SmartRTL is
refused until the next arming (a failsafe then takes its fallback).
"""

from __future__ import annotations

import logging

from sitl.autopilot import Vec3

logger = logging.getLogger(__name__)

SAVE_HZ = 3.0
"""Position samples per second of sim time."""


class SmartPath:
    """The return path of one vehicle: home first, the latest point last."""

    def __init__(self) -> None:
        self.points: list[Vec3] = []
        self.active = False
        """True from arming while the path has room; SmartRTL needs it."""
        self._accuracy_m = 2.0
        self._limit = 300
        self.next_save_s = 0.0
        """Sim time of the next position sample [s]."""

    def start(self, home: Vec3, accuracy_m: float, max_points: int, now: float) -> None:
        """Begin a new path at `home` (arming), with SRTL_ACCURACY and SRTL_POINTS."""
        self.points = [home]
        self._accuracy_m = max(accuracy_m, 0.01)
        self._limit = int(max_points)
        self.active = self._limit >= 2
        self.next_save_s = now

    def sample(self, position: Vec3, now: float) -> str | None:
        """Offer the position at sim time `now` [s]; a text if the path had to be given up."""
        if not self.active or now < self.next_save_s:
            return None
        self.next_save_s = now + 1.0 / SAVE_HZ
        acc2 = self._accuracy_m * self._accuracy_m
        last = self.points[-1]
        if _dist2(position, last) < acc2:
            return None
        for i in range(len(self.points) - 2):  # a loop back to an older point: cut it
            if _dist2(position, self.points[i]) < acc2:
                del self.points[i + 1 :]
                return None
        self.points.append(position)
        if len(self.points) > self._limit:
            self.active = False
            self.points = []
            return "SmartRTL deactivated: buffer full"
        return None

    def pop(self) -> Vec3 | None:
        """The next point on the way home (the latest first), or None when home is reached."""
        return self.points.pop() if self.points else None


def _dist2(a: Vec3, b: Vec3) -> float:
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return dx * dx + dy * dy + dz * dz
