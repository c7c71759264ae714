"""ORCA: the guidance velocity corrected by optimal reciprocal collision avoidance.

van den Berg, Guy, Lin and Manocha, "Reciprocal n-body collision avoidance"
(2011). Each vehicle's preferred velocity is the guidance law's; every
neighbour within range contributes one half-plane of permitted velocities
(the ORCA line, valid for `time_horizon_s`), and the new velocity is the
permitted one closest to the preferred, found by the incremental 2-D linear
program with the 3-D fallback that minimises the largest violation when the
half-planes leave nothing (as in the RVO2 library).

Quadrotors of a swarm fly at similar altitudes, so avoidance works in the
horizontal plane: a neighbour counts only when its altitude difference is,
or at the current climb and sink rates will within the time horizon be,
below `vertical_gap_m`; the vertical velocity is the guidance law's.
Controlled vehicles share the avoidance (responsibility 1/2 each);
uncontrolled airborne vehicles (obstacles) do not react, so their lines carry
full responsibility and are kept hard when the program is infeasible.

Perfect symmetry (two vehicles exactly head-on, a ring closing on its centre)
leaves ORCA braking forever: near contact every neighbour's half-plane forbids
all but retreat (RVO2's examples perturb the preferred velocity for this).
Here, deterministically, a vehicle whose preferred velocity some neighbour
forbids aims `symmetry_bias_rad` to its right, and further right the more it
has stalled (`stall_turn_rad`), so head-on pairs pass right side to right
side and a crossing turns into a roundabout. A vehicle that no neighbour
constrains flies exactly the guidance.
"""

from __future__ import annotations

import math

import numpy as np

from policies.base import NEAR_MISS_M, FleetObservation
from policies.guidance import guidance_velocity

ORCA_RADIUS_M: dict[str, float] = {"quad": 1.0, "nano": 0.2}
"""Per-vehicle radius [m] by airframe: twice it is the separation ORCA keeps
centre to centre (2.0 m for the 1.5 kg quad, above its 1.5 m near-miss
threshold; 0.4 m for the nano, above its 0.3 m). The quad's margin covers its
velocity lag and the server's telemetry delay: with 1.8 m, two quads crossing
through the server came within 1.46 m."""

_EPS = 1e-5

Line = tuple[float, float, float, float]
"""(point x, point y, direction x, direction y); the permitted side is left of the direction."""


class OrcaController:
    """Guidance plus ORCA avoidance, for every vehicle in one call.

    Args:
        radius_m: Radius of one vehicle [m]; the pairwise combined radius is twice it.
        time_horizon_s: How far ahead [s] a velocity must stay collision-free.
        neighbour_dist_m: Horizontal range [m] of neighbours considered; None
            picks one that covers two vehicles closing at full speed within the horizon.
        max_neighbours: Nearest controlled neighbours considered per vehicle
            (obstacles in range always count).
        vertical_gap_m: Altitude difference [m] below which a neighbour counts
            (now or, closing vertically, within the horizon); None: 3 radii.
        time_step_s: Control period [s]; already-overlapping pairs separate within it.
        symmetry_bias_rad: Rightward turn [rad] of a constrained preferred velocity.
        stall_turn_rad: Further turn [rad] in proportion to how far the vehicle's
            speed has fallen below the preferred (a stalled vehicle aims sideways).
        gain_per_s: Guidance gain (see `guidance_velocity`).
        max_vertical_mps: Guidance vertical speed cap [m/s].
    """

    name = "orca"

    def __init__(
        self,
        radius_m: float = ORCA_RADIUS_M["quad"],
        time_horizon_s: float = 2.0,
        neighbour_dist_m: float | None = None,
        max_neighbours: int = 10,
        vertical_gap_m: float | None = None,
        time_step_s: float = 0.1,
        symmetry_bias_rad: float = 0.3,
        stall_turn_rad: float = 1.2,
        gain_per_s: float = 0.8,
        max_vertical_mps: float = 2.0,
    ) -> None:
        for label, value in (
            ("radius_m", radius_m),
            ("time_horizon_s", time_horizon_s),
            ("time_step_s", time_step_s),
        ):
            if not value > 0.0:
                raise ValueError(f"{label} must be positive, got {value}")
        if max_neighbours < 0:
            raise ValueError(f"max_neighbours must be >= 0, got {max_neighbours}")
        self.radius_m = radius_m
        self.time_horizon_s = time_horizon_s
        self.neighbour_dist_m = neighbour_dist_m
        self.max_neighbours = max_neighbours
        self.vertical_gap_m = 3.0 * radius_m if vertical_gap_m is None else vertical_gap_m
        self.time_step_s = time_step_s
        self.symmetry_bias_rad = symmetry_bias_rad
        self.stall_turn_rad = stall_turn_rad
        self.gain_per_s = gain_per_s
        self.max_vertical_mps = max_vertical_mps

    @classmethod
    def for_airframe(cls, airframe: str, **kwargs: float) -> OrcaController:
        """The controller with the radius of a named airframe (`ORCA_RADIUS_M`)."""
        if airframe not in ORCA_RADIUS_M:
            raise ValueError(
                f"no ORCA radius for airframe {airframe!r}; "
                f"known: {', '.join(sorted(ORCA_RADIUS_M))}"
            )
        return cls(radius_m=ORCA_RADIUS_M[airframe], **kwargs)  # type: ignore[arg-type]

    @classmethod
    def for_near_miss(cls, near_miss_m: float, **kwargs: float) -> OrcaController:
        """The controller whose radius follows an airframe's near-miss distance.

        The radius scales with it from the airframe's own (1.5 m quad -> 1.0 m,
        0.3 m nano -> 0.2 m), so a stricter near-miss setting keeps vehicles further apart.
        """
        airframe = "quad" if near_miss_m >= 1.0 else "nano"
        scale = near_miss_m / NEAR_MISS_M[airframe]
        return cls(radius_m=ORCA_RADIUS_M[airframe] * scale, **kwargs)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def setpoints(self, obs: FleetObservation, preferred: np.ndarray | None = None) -> np.ndarray:
        """(N, 3) velocity setpoints [m/s; ENU]: horizontal from ORCA, vertical preferred.

        ``preferred`` replaces the guidance law's velocities as what each vehicle
        would fly alone: ORCA then works as a shield for another controller's
        set-points, changing only those that some neighbour's half-plane forbids.
        """
        if preferred is None:
            pref = guidance_velocity(obs, self.gain_per_s, self.max_vertical_mps)
        else:
            pref = np.array(preferred, dtype=float, copy=True)
        n = len(obs)
        if n == 0:
            return pref
        lines, hard = self._lines(obs)
        out = pref.copy()
        max_speed = np.asarray(obs.max_speed_mps, dtype=float).tolist()
        pref_xy = pref[:, :2].tolist()
        vel_xy = np.asarray(obs.velocities)[:, :2].tolist()
        for i in range(n):
            vx, vy = pref_xy[i]
            if all(_det(dx, dy, px - vx, py - vy) <= 0.0 for px, py, dx, dy in lines[i]):
                continue
            want = math.hypot(vx, vy)
            stall = 1.0 - math.hypot(*vel_xy[i]) / want if want > 1e-9 else 0.0
            b = self.symmetry_bias_rad + self.stall_turn_rad * min(max(stall, 0.0), 1.0)
            cos_b, sin_b = math.cos(b), math.sin(b)
            turned = (cos_b * vx + sin_b * vy, -sin_b * vx + cos_b * vy)
            out[i, 0], out[i, 1] = solve_velocity(lines[i], hard[i], max_speed[i], turned)
        return out

    def _lines(self, obs: FleetObservation) -> tuple[list[list[Line]], list[int]]:
        """ORCA lines of every vehicle (obstacle lines first), and how many of each are hard."""
        n = len(obs)
        pos, vel = obs.all_positions(), obs.all_velocities()
        total = pos.shape[0]
        combined = 2.0 * self.radius_m
        reach = self.neighbour_dist_m
        if reach is None:
            top = float(np.max(obs.max_speed_mps)) if n else 0.0
            reach = 2.0 * top * self.time_horizon_s + combined
        d_xy = pos[None, :, :2] - pos[:n, None, :2]
        dist_sq = np.einsum("ijk,ijk->ij", d_xy, d_xy)
        dz = pos[None, :, 2] - pos[:n, None, 2]
        dvz = vel[None, :, 2] - vel[:n, None, 2]
        near = (dist_sq < reach * reach) & (
            closest_vertical_gap(dz, dvz, self.time_horizon_s) < self.vertical_gap_m
        )
        known = np.isfinite(pos).all(axis=1) & np.isfinite(vel).all(axis=1)
        near &= known[None, :] & known[:n, None]
        near[np.arange(n), np.arange(n)] = False
        key = np.where(near, dist_sq, np.inf)
        k = min(self.max_neighbours, n - 1)
        nbr_agents = np.argsort(key[:, :n], axis=1, kind="stable")[:, :k]
        nbr_obst = np.broadcast_to(np.arange(n, total), (n, total - n))
        nbr = np.concatenate([nbr_obst, nbr_agents], axis=1)
        valid = np.isfinite(np.take_along_axis(key, nbr, axis=1))
        resp = np.concatenate([np.ones(total - n), np.full(k, 0.5)])
        rows = np.broadcast_to(np.arange(n)[:, None], nbr.shape)
        table = orca_lines(
            pos[nbr, :2] - pos[rows, :2],
            vel[rows, :2],
            vel[nbr, :2],
            combined,
            self.time_horizon_s,
            self.time_step_s,
            resp[None, :],
        )
        table_l, valid_l = table.tolist(), valid.tolist()
        lines = [
            [tuple(t) for t, ok in zip(row, oks, strict=True) if ok]
            for row, oks in zip(table_l, valid_l, strict=True)
        ]
        hard = valid[:, : total - n].sum(axis=1).tolist()
        return lines, hard  # type: ignore[return-value]


def closest_vertical_gap(dz: np.ndarray, dvz: np.ndarray, horizon_s: float) -> np.ndarray:
    """Smallest |altitude difference| [m] within the horizon at the current vertical speeds.

    A neighbour climbing or sinking toward the own altitude counts before it
    gets there, while there is still time to step aside horizontally.
    """
    later = dz + dvz * horizon_s
    crosses = np.sign(dz) != np.sign(later)
    return np.where(crosses, 0.0, np.minimum(np.abs(dz), np.abs(later)))


def orca_lines(
    rel_pos: np.ndarray,
    own_vel: np.ndarray,
    other_vel: np.ndarray,
    combined_radius: float,
    time_horizon_s: float,
    time_step_s: float,
    responsibility: np.ndarray | float = 0.5,
) -> np.ndarray:
    """(..., 4) ORCA lines (point, direction) of pairs, vectorised over leading axes.

    `rel_pos` is the neighbour's position minus the own [m], velocities are
    [m/s]; all (..., 2). The permitted velocities lie left of each directed
    line. The line is found by projecting the relative velocity onto the
    boundary of the truncated velocity obstacle (cut-off circle or a leg), or,
    for a pair already overlapping, onto the cut-off circle of one time step.
    """
    rel_vel = own_vel - other_vel
    rx, ry = rel_pos[..., 0], rel_pos[..., 1]
    dist_sq = rx * rx + ry * ry
    r = combined_radius
    apart = dist_sq > r * r
    inv_t = np.where(apart, 1.0 / time_horizon_s, 1.0 / time_step_s)
    w = rel_vel - inv_t[..., None] * rel_pos
    w_len = np.sqrt(np.einsum("...k,...k->...", w, w))
    safe_len = np.maximum(w_len, 1e-12)
    unit_w = np.where(
        (w_len > 1e-12)[..., None],
        w / safe_len[..., None],
        np.stack([-rx, -ry], axis=-1) / np.sqrt(np.maximum(dist_sq, 1e-24))[..., None],
    )
    dot1 = np.einsum("...k,...k->...", w, rel_pos)
    on_circle = ~apart | ((dot1 < 0.0) & (dot1 * dot1 > r * r * w_len * w_len))
    circle_dir = np.stack([unit_w[..., 1], -unit_w[..., 0]], axis=-1)
    circle_u = (r * inv_t - w_len)[..., None] * unit_w
    leg = np.sqrt(np.maximum(dist_sq - r * r, 0.0))
    inv_d = 1.0 / np.maximum(dist_sq, 1e-24)
    left = (rx * w[..., 1] - ry * w[..., 0]) > 0.0
    left_dir = np.stack([rx * leg - ry * r, rx * r + ry * leg], axis=-1)
    right_dir = -np.stack([rx * leg + ry * r, -rx * r + ry * leg], axis=-1)
    leg_dir = np.where(left[..., None], left_dir, right_dir) * inv_d[..., None]
    leg_u = np.einsum("...k,...k->...", rel_vel, leg_dir)[..., None] * leg_dir - rel_vel
    direction = np.where(on_circle[..., None], circle_dir, leg_dir)
    u = np.where(on_circle[..., None], circle_u, leg_u)
    point = own_vel + np.asarray(responsibility)[..., None] * u
    return np.concatenate([point, direction], axis=-1)


def solve_velocity(
    lines: list[Line], n_hard: int, max_speed: float, preferred: tuple[float, float]
) -> tuple[float, float]:
    """The velocity inside the speed circle closest to `preferred` that every line permits.

    When no velocity satisfies all lines, the one that violates the soft
    lines (those after the first `n_hard`) least, keeping the hard ones.
    """
    fail, result = _lp2(lines, max_speed, preferred, False)
    if fail < len(lines):
        result = _lp3(lines, n_hard, fail, max_speed, result)
    return result


def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


def _lp1(
    lines: list[Line], n: int, radius: float, opt: tuple[float, float], direction_opt: bool
) -> tuple[float, float] | None:
    """Optimum on line `n` within the circle and lines 0..n-1, or None if that segment is empty."""
    px, py, dx, dy = lines[n]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        return None
    root = math.sqrt(disc)
    t_left, t_right = -dot - root, -dot + root
    for i in range(n):
        qx, qy, ex, ey = lines[i]
        denom = _det(dx, dy, ex, ey)
        numer = _det(ex, ey, px - qx, py - qy)
        if abs(denom) <= _EPS:
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if opt[0] * dx + opt[1] * dy > 0.0 else t_left
    else:
        t = min(max(dx * (opt[0] - px) + dy * (opt[1] - py), t_left), t_right)
    return px + t * dx, py + t * dy


def _lp2(
    lines: list[Line], radius: float, opt: tuple[float, float], direction_opt: bool
) -> tuple[int, tuple[float, float]]:
    """Incremental 2-D program; returns the index of the first infeasible line (or len) and
    the optimum so far."""
    ox, oy = opt
    if direction_opt:
        result = (ox * radius, oy * radius)
    else:
        norm = math.hypot(ox, oy)
        result = (ox / norm * radius, oy / norm * radius) if norm > radius else (ox, oy)
    for i, (px, py, dx, dy) in enumerate(lines):
        if _det(dx, dy, px - result[0], py - result[1]) > 0.0:
            new = _lp1(lines, i, radius, opt, direction_opt)
            if new is None:
                return i, result
            result = new
    return len(lines), result


def _lp3(
    lines: list[Line], n_hard: int, begin: int, radius: float, result: tuple[float, float]
) -> tuple[float, float]:
    """3-D fallback: minimise the largest violation of the soft lines, the hard ones held."""
    distance = 0.0
    for i in range(begin, len(lines)):
        px, py, dx, dy = lines[i]
        if _det(dx, dy, px - result[0], py - result[1]) <= distance:
            continue
        projected: list[Line] = list(lines[:n_hard])
        for j in range(n_hard, i):
            qx, qy, ex, ey = lines[j]
            det = _det(dx, dy, ex, ey)
            if abs(det) <= _EPS:
                if dx * ex + dy * ey > 0.0:
                    continue
                cx, cy = 0.5 * (px + qx), 0.5 * (py + qy)
            else:
                s = _det(ex, ey, px - qx, py - qy) / det
                cx, cy = px + s * dx, py + s * dy
            bx, by = ex - dx, ey - dy
            norm = math.hypot(bx, by)
            projected.append((cx, cy, bx / norm, by / norm))
        fail, candidate = _lp2(projected, radius, (-dy, dx), True)
        if fail >= len(projected):
            result = candidate
        distance = _det(dx, dy, px - result[0], py - result[1])
    return result
