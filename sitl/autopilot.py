"""Onboard cascaded controller: position -> velocity -> tilt -> body rates -> motors.

Runs at the control rate in the simulator's ENU world frame. The position
loop plans its approach with a square-root law (the ArduPilot
``sqrt_controller``), so a long step decelerates within the airframe's budget
instead of overshooting. The velocity loop has bounded integrators with
conditional integration (anti-windup) and an acceleration limit set by the
maximum tilt. Tilt follows a geometric attitude error on SO(3), yaw follows
its wrapped heading error, and a rate loop turns body-rate errors into
torques for the mixer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.frames import wrap_pi
from sitl.mixer import Mixer
from sitl.physics import RigidState
from sitl.vehicle_models import GRAVITY_MPS2, VehicleModel

Vec3 = tuple[float, float, float]
SLEW_TAPER_S = 0.25
"""Time constant [s] of the end of an acceleration-limited velocity change: a change ramps at
the limit until within limit * SLEW_TAPER_S of its end, then closes exponentially, so the
vehicle's attitude lag does not overshoot the new velocity (a jerk limit's work)."""


@dataclass(frozen=True)
class Target:
    """What the controller should do; every field in the simulator's ENU frame.

    Position only holds a point, velocity only flies a velocity, both fly
    toward the point with the velocity as feed-forward. Neither holds the
    current velocity at zero. A missing yaw keeps the last heading.
    """

    position: Vec3 | None = None
    """Position set-point [m; world ENU, ground reference point]."""
    velocity: Vec3 | None = None
    """Velocity set-point or feed-forward [m/s; world ENU]."""
    yaw: float | None = None
    """Heading [rad; counter-clockwise from east]."""
    yaw_rate: float | None = None
    """Heading rate [rad/s; counter-clockwise], used when `yaw` is None."""
    max_speed_xy: float | None = None
    """Horizontal speed cap below the model's own [m/s]; None: the model's."""
    max_accel_xy: float | None = None
    """Horizontal acceleration limit [m/s^2] (WPNAV_ACCEL): the velocity command changes by at
    most this much per second, and approaches brake at it; None: the model's braking only."""


def _clamp(x: float, bound: float) -> float:
    return -bound if x < -bound else (bound if x > bound else x)


def sqrt_controller(error: float, kp: float, accel: float) -> float:
    """Velocity that closes `error` [m]: linear near zero, sqrt(2 a d) far away."""
    linear = accel / (kp * kp)
    mag = abs(error)
    if mag <= linear:
        return kp * error
    return math.copysign(math.sqrt(2.0 * accel * (mag - 0.5 * linear)), error)


class Autopilot:
    """The cascaded PID controller of one vehicle.

    Args:
        model: Airframe, gains and limits.
        dt: Control period [s].
    """

    def __init__(self, model: VehicleModel, dt: float) -> None:
        self.model = model
        self.dt = dt
        self.mixer = Mixer(model)
        self._a_max_xy = GRAVITY_MPS2 * math.tan(model.limits.max_tilt_rad)
        self._tan_tilt = math.tan(model.limits.max_tilt_rad)
        self._ff_gain = min(1.0, dt / 0.05)
        self._taper = min(1.0, dt / SLEW_TAPER_S)
        self.reset()

    def reset(self, yaw: float | None = None) -> None:
        """Clear integrators; hold `yaw` [rad] (or the current heading if None)."""
        self._ix = self._iy = self._iz = 0.0
        self._yaw_sp = yaw
        self._v_prev: Vec3 | None = None
        self._a_ff: Vec3 = (0.0, 0.0, 0.0)

    @property
    def yaw_setpoint(self) -> float | None:
        """Heading being held [rad; counter-clockwise from east]."""
        return self._yaw_sp

    def update(self, s: RigidState, target: Target) -> list[float]:
        """One control step; returns the four motor speed commands [rpm]."""
        vx, vy, vz = self._velocity_command(s, target)
        ax, ay, az = self._acceleration_command(s, vx, vy, vz)
        if target.yaw is not None:
            self._yaw_sp = target.yaw
        elif self._yaw_sp is None:
            self._yaw_sp = s.yaw
        elif target.yaw_rate is not None:
            self._yaw_sp = wrap_pi(self._yaw_sp + target.yaw_rate * self.dt)
        return self._attitude_and_rates(s, ax, ay, az, target.yaw_rate or 0.0)

    def _velocity_command(self, s: RigidState, t: Target) -> Vec3:
        lim, g = self.model.limits, self.model.gains
        vx = vy = vz = 0.0
        accel = t.max_accel_xy
        if t.position is not None:
            ex, ey, ez = t.position[0] - s.x, t.position[1] - s.y, t.position[2] - s.z
            dist = math.hypot(ex, ey)
            if dist > 1e-9:
                decel = lim.decel_xy_mps2 if accel is None else min(lim.decel_xy_mps2, accel)
                speed = sqrt_controller(dist, g.pos_p_xy, decel)
                vx, vy = speed * ex / dist, speed * ey / dist
            vz = sqrt_controller(ez, g.pos_p_z, 0.5 * lim.max_accel_z_mps2)
        if t.velocity is not None:
            vx, vy, vz = vx + t.velocity[0], vy + t.velocity[1], vz + t.velocity[2]
        cap = lim.max_speed_xy_mps
        if t.max_speed_xy is not None:
            cap = min(cap, t.max_speed_xy)
        speed_xy = math.hypot(vx, vy)
        if speed_xy > cap:
            k = cap / speed_xy
            vx, vy = vx * k, vy * k
        if accel is not None:
            vx, vy = self._slew_xy(s, vx, vy, accel * self.dt)
        vz = min(max(vz, -lim.max_descent_mps), lim.max_climb_mps)
        return (vx, vy, vz)

    def _slew_xy(self, s: RigidState, vx: float, vy: float, step: float) -> tuple[float, float]:
        """Move the horizontal velocity command toward (vx, vy) by at most `step` [m/s] from
        the last one (the vehicle's own velocity on the first step after a reset), the last
        part of a change exponentially (SLEW_TAPER_S)."""
        px, py = (s.vx, s.vy) if self._v_prev is None else (self._v_prev[0], self._v_prev[1])
        dx, dy = vx - px, vy - py
        d = math.hypot(dx, dy)
        if d == 0.0:
            return (vx, vy)
        k = min(step / d, self._taper)
        if k >= 1.0:
            return (vx, vy)
        return (px + dx * k, py + dy * k)

    def _acceleration_command(self, s: RigidState, vx: float, vy: float, vz: float) -> Vec3:
        m, g, lim, dt = self.model, self.model.gains, self.model.limits, self.dt
        ex, ey, ez = vx - s.vx, vy - s.vy, vz - s.vz
        # Feed-forward of the model's own drag at the commanded velocity, so the
        # integrators only carry what the model does not know.
        k_drag = (m.drag_lin + m.drag_quad * math.sqrt(vx * vx + vy * vy + vz * vz)) / m.mass_kg
        fx, fy, fz = self._accel_feed_forward(vx, vy, vz)
        ax = g.vel_p_xy * ex + self._ix + k_drag * vx + fx
        ay = g.vel_p_xy * ey + self._iy + k_drag * vy + fy
        az = g.vel_p_z * ez + self._iz + k_drag * vz + fz
        a_xy = math.hypot(ax, ay)
        sat_xy = a_xy > self._a_max_xy
        if sat_xy:
            k = self._a_max_xy / a_xy
            ax, ay = ax * k, ay * k
        sat_z = abs(az) > lim.max_accel_z_mps2
        az = _clamp(az, lim.max_accel_z_mps2)
        imax = g.vel_i_max
        if not sat_xy:
            self._ix = _clamp(self._ix + g.vel_i_xy * ex * dt, imax)
            self._iy = _clamp(self._iy + g.vel_i_xy * ey * dt, imax)
        if not sat_z:
            self._iz = _clamp(self._iz + g.vel_i_z * ez * dt, imax)
        return (ax, ay, az)

    def _accel_feed_forward(self, vx: float, vy: float, vz: float) -> Vec3:
        """Low-passed derivative of the velocity command [m/s^2; ENU]."""
        prev, self._v_prev = self._v_prev, (vx, vy, vz)
        if prev is None:
            return self._a_ff
        k, inv_dt = self._ff_gain, 1.0 / self.dt
        ax, ay, az = self._a_ff
        ax += k * ((vx - prev[0]) * inv_dt - ax)
        ay += k * ((vy - prev[1]) * inv_dt - ay)
        az += k * ((vz - prev[2]) * inv_dt - az)
        self._a_ff = (ax, ay, az)
        return self._a_ff

    def _attitude_and_rates(
        self, s: RigidState, ax: float, ay: float, az: float, yaw_rate_ff: float
    ) -> list[float]:
        m, g, lim = self.model, self.model.gains, self.model.limits
        fx, fy = m.mass_kg * ax, m.mass_kg * ay
        fz = max(m.mass_kg * (GRAVITY_MPS2 + az), 0.1 * m.weight_n)
        f_xy = math.hypot(fx, fy)
        f_xy_max = fz * self._tan_tilt
        if f_xy > f_xy_max:
            fx, fy = fx * f_xy_max / f_xy, fy * f_xy_max / f_xy
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx / norm, fy / norm, fz / norm
        yaw_sp = self._yaw_sp if self._yaw_sp is not None else s.yaw
        cx, cy = math.cos(yaw_sp), math.sin(yaw_sp)
        b2x, b2y, b2z = -b3z * cy, b3z * cx, b3x * cy - b3y * cx
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        r = s.rot
        # M = Rd^T R; the tilt error is the skew part of M (Lee et al. 2010).
        m21 = b3x * r[1] + b3y * r[4] + b3z * r[7]
        m12 = b2x * r[2] + b2y * r[5] + b2z * r[8]
        m02 = b1x * r[2] + b1y * r[5] + b1z * r[8]
        m20 = b3x * r[0] + b3y * r[3] + b3z * r[6]
        e_roll, e_pitch = 0.5 * (m21 - m12), 0.5 * (m02 - m20)
        e_yaw = wrap_pi(yaw_sp - s.yaw)
        rmax, ymax = lim.max_rate_tilt_radps, lim.max_rate_yaw_radps
        wx = _clamp(-g.att_p_tilt * e_roll, rmax)
        wy = _clamp(-g.att_p_tilt * e_pitch, rmax)
        wz = _clamp(g.att_p_yaw * e_yaw + yaw_rate_ff, ymax)
        p, q, rr = s.p, s.q, s.r
        tx = m.ixx * g.rate_p_tilt * (wx - p) + (m.izz - m.iyy) * q * rr
        ty = m.iyy * g.rate_p_tilt * (wy - q) + (m.ixx - m.izz) * rr * p
        tz = m.izz * g.rate_p_yaw * (wz - rr) + (m.iyy - m.ixx) * p * q
        thrust = max(fx * r[2] + fy * r[5] + fz * r[8], 0.0)
        return self.mixer.motor_speeds(thrust, tx, ty, tz)
