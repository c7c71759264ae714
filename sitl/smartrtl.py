"""The path SmartRTL retraces: ArduCopter's AP_SmartRTL, kept short as it is recorded.

From arming, while the vehicle flies in any other mode, its position is
sampled at SAVE_HZ (ArduCopter's rate) and kept as a point once it is
SRTL_ACCURACY from the last kept one. A new point that comes back within
SRTL_ACCURACY of an older part of the path (a point or leg up to the third-last
point) closes a loop, and the loop is cut there, so the way home never flies it.

Every SIMPLIFY_EVERY new points, and whenever a new point makes the path longer
than SRTL_POINTS, the path is cleaned up in two steps, as ArduCopter does:

* simplification (Ramer-Douglas-Peucker, 3-D distance to the segment) drops each
  point within SIMPLIFY_EPSILON_SHARE * SRTL_ACCURACY of the line between the
  points kept around it, so a straight leg costs two points. A pass covers the
  points since the last pass, from the point that one ended on, and keeps both
  ends: home and the latest point always stay, and a dropped point lies within
  epsilon of the path as kept for good (kept points are not simplified again,
  which would let the error add up);
* pruning cuts loops whose legs pass within PRUNE_DELTA_SHARE * SRTL_ACCURACY of
  each other (segment to segment, so legs that cross between samples count too),
  the loop replaced by the point halfway between them. ArduCopter removes loops
  only when nearly full and on entering SmartRTL; nothing cleans up on entering
  it here, so they go at every cleanup.

Only if the path is still too long after both is it deactivated, as ArduCopter
does, and SmartRTL is refused until the next arming (a failsafe then takes its
fallback). The cost stays bounded: the loop check is one pass over the path per
new point, a cleanup simplifies only the new points and checks only new legs.
"""

from __future__ import annotations

import logging

from sitl.autopilot import Vec3

logger = logging.getLogger(__name__)

SAVE_HZ = 3.0
"""Position samples per second of sim time."""
SIMPLIFY_EVERY = 50
"""New points that start a simplification pass (SMARTRTL_CLEANUP_POINT_TRIGGER)."""
SIMPLIFY_EPSILON_SHARE = 0.5
"""How far from the kept path a dropped point may lie, per SRTL_ACCURACY
(SMARTRTL_SIMPLIFY_EPSILON)."""
PRUNE_DELTA_SHARE = 0.99
"""How close two legs must pass to be a loop, per SRTL_ACCURACY (SMARTRTL_PRUNING_DELTA)."""


class SmartPath:
    """The return path of one vehicle: home first, the latest point last."""

    def __init__(self) -> None:
        self.points: list[Vec3] = []
        self.active = False
        """True from arming while the path has room; SmartRTL needs it."""
        self._accuracy_m = 2.0
        self._limit = 300
        self._simplified = 0
        """Leading points a simplification pass has seen (the last of them starts the next)."""
        self._pruned = 0
        """Leading points whose legs have all been checked against each other for loops."""
        self.next_save_s = 0.0
        """Sim time of the next position sample [s]."""

    def start(self, home: Vec3, accuracy_m: float, max_points: int, now: float) -> None:
        """Begin a new path at `home` (arming), with SRTL_ACCURACY and SRTL_POINTS."""
        self.points = [home]
        self._accuracy_m = max(accuracy_m, 0.01)
        self._limit = int(max_points)
        self._simplified = self._pruned = 0
        self.active = self._limit >= 2
        self.next_save_s = now

    def sample(self, position: Vec3, now: float) -> str | None:
        """Offer the position at sim time `now` [s]; a text if the path had to be given up."""
        if not self.active or now < self.next_save_s:
            return None
        self.next_save_s = now + 1.0 / SAVE_HZ
        if _dist2(position, self.points[-1]) < self._accuracy_m * self._accuracy_m:
            return None
        if self._cut_loop_to(position):
            return None
        self.points.append(position)
        full = len(self.points) > self._limit
        if full or len(self.points) - min(self._simplified, len(self.points)) >= SIMPLIFY_EVERY:
            self._simplify()
            self._prune()
        if len(self.points) > self._limit:
            self.active = False
            self.points = []
            return "SmartRTL deactivated: buffer full"
        return None

    def pop(self) -> Vec3 | None:
        """The next point on the way home (the latest first), or None when home is reached."""
        point = self.points.pop() if self.points else None
        self._forget_after(len(self.points))
        return point

    def _cut_loop_to(self, position: Vec3) -> bool:
        """Cut the path back to the oldest stretch `position` is within SRTL_ACCURACY of."""
        pts, acc = self.points, self._accuracy_m
        acc2 = acc * acc
        last_checked = len(pts) - 3
        for i in range(last_checked + 1):
            a = pts[i]
            b = pts[i + 1] if i < last_checked else a
            if _far_apart(position, position, a, b, acc):  # a cheap test first
                continue
            closest = _closest_on_segment(position, a, b)
            if _dist2(position, closest) < acc2:
                del pts[i + 1 :]
                self._forget_after(i + 1)
                if _dist2(closest, pts[i]) >= acc2:
                    pts.append(closest)
                return True
        return False

    def _forget_after(self, count: int) -> None:
        """The path now ends after `count` points: later ones are new to both cleanups."""
        self._simplified = min(self._simplified, count)
        self._pruned = min(self._pruned, count)

    def _simplify(self) -> None:
        """Simplify the points recorded since the last pass, from the point it ended on."""
        pts = self.points
        first = max(min(self._simplified, len(pts)) - 1, 0)
        pts[first:] = _douglas_peucker(pts[first:], SIMPLIFY_EPSILON_SHARE * self._accuracy_m)
        self._simplified = len(pts)
        self._pruned = min(self._pruned, first + 1)

    def _prune(self) -> None:
        """Cut every loop whose legs pass within the pruning distance, checking new legs only."""
        pts = self.points
        delta = PRUNE_DELTA_SHARE * self._accuracy_m
        delta2 = delta * delta
        i = max(min(self._pruned, len(pts)), 3)
        while i < len(pts):  # leg i runs from point i - 1 to point i
            for j in range(1, i - 1):  # every older leg but the one touching leg i
                if _far_apart(pts[j - 1], pts[j], pts[i - 1], pts[i], delta):
                    continue
                gap2, midpoint = _segment_gap(pts[j - 1], pts[j], pts[i - 1], pts[i])
                if gap2 < delta2:
                    pts[j:i] = [midpoint]
                    i = j - 1  # the two legs meeting at the midpoint are new: check them
                    break
            i += 1
        self._pruned = len(pts)


def _douglas_peucker(stretch: list[Vec3], epsilon_m: float) -> list[Vec3]:
    """The points of `stretch` to keep: its ends, and whatever lies over `epsilon_m` off."""
    keep = [True] + [False] * (len(stretch) - 2) + [True] if len(stretch) >= 2 else [True]
    eps2 = epsilon_m * epsilon_m
    todo = [(0, len(stretch) - 1)]
    while todo:
        a, b = todo.pop()
        far, far2 = a, eps2
        for k in range(a + 1, b):
            d2 = _dist2(stretch[k], _closest_on_segment(stretch[k], stretch[a], stretch[b]))
            if d2 > far2:
                far, far2 = k, d2
        if far != a:
            keep[far] = True
            todo += [(a, far), (far, b)]
    return [p for p, kept in zip(stretch, keep, strict=True) if kept]


def _closest_on_segment(p: Vec3, a: Vec3, b: Vec3) -> Vec3:
    """The point of segment a-b nearest to `p`."""
    ux, uy, uz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    uu = ux * ux + uy * uy + uz * uz
    if uu <= 0.0:
        return a
    t = ((p[0] - a[0]) * ux + (p[1] - a[1]) * uy + (p[2] - a[2]) * uz) / uu
    t = _clamp01(t)
    return (a[0] + t * ux, a[1] + t * uy, a[2] + t * uz)


def _far_apart(p1: Vec3, p2: Vec3, p3: Vec3, p4: Vec3, gap_m: float) -> bool:
    """Whether segments p1-p2 and p3-p4 are over `gap_m` apart east or north (a cheap test)."""
    return (
        min(p1[0], p2[0]) - max(p3[0], p4[0]) > gap_m
        or min(p3[0], p4[0]) - max(p1[0], p2[0]) > gap_m
        or min(p1[1], p2[1]) - max(p3[1], p4[1]) > gap_m
        or min(p3[1], p4[1]) - max(p1[1], p2[1]) > gap_m
    )


def _segment_gap(p1: Vec3, p2: Vec3, p3: Vec3, p4: Vec3) -> tuple[float, Vec3]:
    """Squared closest distance between segments p1-p2 and p3-p4, and the point halfway."""
    d1 = (p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2])
    d2 = (p4[0] - p3[0], p4[1] - p3[1], p4[2] - p3[2])
    r = (p1[0] - p3[0], p1[1] - p3[1], p1[2] - p3[2])
    a, e, f, c = _dot(d1, d1), _dot(d2, d2), _dot(d2, r), _dot(d1, r)
    if a <= 0.0 or e <= 0.0:  # a segment that is a point
        s = _clamp01(-c / a) if a > 0.0 else 0.0
        t = _clamp01(f / e) if a <= 0.0 < e else 0.0
    else:
        b = _dot(d1, d2)
        denom = a * e - b * b
        s = _clamp01((b * f - c * e) / denom) if denom > 1e-12 * a * e else 0.0  # 0: parallel
        t = (b * s + f) / e
        if t < 0.0 or t > 1.0:  # past an end of p3-p4: take that end, and the s nearest it
            t = _clamp01(t)
            s = _clamp01((t * b - c) / a)
    c1 = (p1[0] + s * d1[0], p1[1] + s * d1[1], p1[2] + s * d1[2])
    c2 = (p3[0] + t * d2[0], p3[1] + t * d2[1], p3[2] + t * d2[2])
    mid = ((c1[0] + c2[0]) / 2.0, (c1[1] + c2[1]) / 2.0, (c1[2] + c2[2]) / 2.0)
    return _dist2(c1, c2), mid


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _clamp01(x: float) -> float:
    return min(max(x, 0.0), 1.0)


def _dist2(a: Vec3, b: Vec3) -> float:
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return dx * dx + dy * dy + dz * dz
