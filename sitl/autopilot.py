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
_TWO_PI = 2.0 * math.pi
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


def sqrt_controller(error: float, kp: float, accel: float) -> float:
    """Velocity that closes `error` [m]: linear near zero, sqrt(2 a d) far away."""
    linear = accel / (kp * kp)
    mag = abs(error)
    if mag <= linear:
        return kp * error
    return math.copysign(math.sqrt(2.0 * accel * (mag - 0.5 * linear)), error)


class Autopilot:
    """The cascaded PID controller of one vehicle.

    Gains and limits are read into plain floats once (the model is frozen): the update runs
    every control step of every vehicle, in the SITL and in the training simulation, and
    attribute chains were a good part of its cost.

    Args:
        model: Airframe, gains and limits.
        dt: Control period [s].
    """

    def __init__(self, model: VehicleModel, dt: float) -> None:
        self.model = model
        self.dt = dt
        self.mixer = Mixer(model)
        g, lim = model.gains, model.limits
        self._tan_tilt = math.tan(lim.max_tilt_rad)
        self._a_max_xy = GRAVITY_MPS2 * math.tan(lim.max_tilt_rad)
        self._ff_gain = min(1.0, dt / 0.05)
        self._inv_dt = 1.0 / dt
        self._taper = min(1.0, dt / SLEW_TAPER_S)
        self._pos_p_xy, self._pos_p_z = g.pos_p_xy, g.pos_p_z
        self._decel_xy = lim.decel_xy_mps2
        self._linear_xy = lim.decel_xy_mps2 / (g.pos_p_xy * g.pos_p_xy)
        self._accel_z = 0.5 * lim.max_accel_z_mps2
        self._linear_z = self._accel_z / (g.pos_p_z * g.pos_p_z)
        self._max_speed_xy = lim.max_speed_xy_mps
        self._max_climb, self._max_descent = lim.max_climb_mps, lim.max_descent_mps
        self._max_accel_z = lim.max_accel_z_mps2
        self._vel_p_xy, self._vel_p_z = g.vel_p_xy, g.vel_p_z
        self._vel_i_xy, self._vel_i_z, self._vel_i_max = g.vel_i_xy, g.vel_i_z, g.vel_i_max
        self._drag_lin, self._drag_quad, self._mass = model.drag_lin, model.drag_quad, model.mass_kg
        self._f_z_min = 0.1 * model.weight_n
        self._neg_att_p_tilt, self._att_p_yaw = -g.att_p_tilt, g.att_p_yaw
        self._rate_max, self._yaw_rate_max = lim.max_rate_tilt_radps, lim.max_rate_yaw_radps
        self._kx = model.ixx * g.rate_p_tilt
        self._ky = model.iyy * g.rate_p_tilt
        self._kz = model.izz * g.rate_p_yaw
        self._cx = model.izz - model.iyy
        self._cy = model.ixx - model.izz
        self._cz = model.iyy - model.ixx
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
        yaw_sp = self._yaw_sp
        if target.yaw is not None:
            self._yaw_sp = yaw_sp = target.yaw
        elif yaw_sp is None:
            self._yaw_sp = yaw_sp = s.yaw
        elif target.yaw_rate is not None:
            self._yaw_sp = yaw_sp = wrap_pi(yaw_sp + target.yaw_rate * self.dt)
        return self._attitude_and_rates(s, ax, ay, az, yaw_sp, target.yaw_rate or 0.0)

    def _velocity_command(self, s: RigidState, t: Target) -> Vec3:
        vx = vy = vz = 0.0
        accel = t.max_accel_xy
        pos = t.position
        if pos is not None:
            ex, ey, ez = pos[0] - s.x, pos[1] - s.y, pos[2] - s.z
            dist = math.hypot(ex, ey)
            if dist > 1e-9:
                kp = self._pos_p_xy
                if accel is not None and accel < self._decel_xy:  # min(decel, accel)
                    decel = accel
                    linear = decel / (kp * kp)
                else:
                    decel, linear = self._decel_xy, self._linear_xy
                # sqrt_controller(dist, kp, decel), dist > 0
                if dist <= linear:
                    speed = kp * dist
                else:
                    speed = math.sqrt(2.0 * decel * (dist - 0.5 * linear))
                vx, vy = speed * ex / dist, speed * ey / dist
            linear = self._linear_z
            if abs(ez) <= linear:
                vz = self._pos_p_z * ez
            else:
                vz = math.copysign(math.sqrt(2.0 * self._accel_z * (abs(ez) - 0.5 * linear)), ez)
        vel = t.velocity
        if vel is not None:
            vx, vy, vz = vx + vel[0], vy + vel[1], vz + vel[2]
        cap = self._max_speed_xy
        if t.max_speed_xy is not None and t.max_speed_xy < cap:
            cap = t.max_speed_xy
        speed_xy = math.hypot(vx, vy)
        if speed_xy > cap:
            k = cap / speed_xy
            vx, vy = vx * k, vy * k
        if accel is not None:
            vx, vy = self._slew_xy(s, vx, vy, accel * self.dt)
        if vz < -self._max_descent:
            vz = -self._max_descent
        elif vz > self._max_climb:
            vz = self._max_climb
        return (vx, vy, vz)

    def _slew_xy(self, s: RigidState, vx: float, vy: float, step: float) -> tuple[float, float]:
        """Move the horizontal velocity command toward (vx, vy) by at most `step` [m/s] from
        the last one (the vehicle's own velocity on the first step after a reset), the last
        part of a change exponentially (SLEW_TAPER_S)."""
        prev = self._v_prev
        px, py = (s.vx, s.vy) if prev is None else (prev[0], prev[1])
        dx, dy = vx - px, vy - py
        d = math.hypot(dx, dy)
        if d == 0.0:
            return (vx, vy)
        k = min(step / d, self._taper)
        if k >= 1.0:
            return (vx, vy)
        return (px + dx * k, py + dy * k)

    def _acceleration_command(self, s: RigidState, vx: float, vy: float, vz: float) -> Vec3:
        dt = self.dt
        ex, ey, ez = vx - s.vx, vy - s.vy, vz - s.vz
        # Feed-forward of the model's own drag at the commanded velocity, so the
        # integrators only carry what the model does not know.
        k_drag = (self._drag_lin + self._drag_quad * math.sqrt(vx * vx + vy * vy + vz * vz)) / (
            self._mass
        )
        # Feed-forward of the commanded acceleration: the low-passed derivative of the
        # velocity command (none on the first step after a reset).
        prev, self._v_prev = self._v_prev, (vx, vy, vz)
        fx, fy, fz = self._a_ff
        if prev is not None:
            k, inv_dt = self._ff_gain, self._inv_dt
            fx += k * ((vx - prev[0]) * inv_dt - fx)
            fy += k * ((vy - prev[1]) * inv_dt - fy)
            fz += k * ((vz - prev[2]) * inv_dt - fz)
            self._a_ff = (fx, fy, fz)
        ax = self._vel_p_xy * ex + self._ix + k_drag * vx + fx
        ay = self._vel_p_xy * ey + self._iy + k_drag * vy + fy
        az = self._vel_p_z * ez + self._iz + k_drag * vz + fz
        a_xy = math.hypot(ax, ay)
        a_max = self._a_max_xy
        imax = self._vel_i_max
        if a_xy > a_max:
            k = a_max / a_xy
            ax, ay = ax * k, ay * k
        else:
            ki = self._vel_i_xy
            ix = self._ix + ki * ex * dt
            iy = self._iy + ki * ey * dt
            self._ix = -imax if ix < -imax else (imax if ix > imax else ix)
            self._iy = -imax if iy < -imax else (imax if iy > imax else iy)
        az_max = self._max_accel_z
        if az > az_max:
            az = az_max
        elif az < -az_max:
            az = -az_max
        else:
            iz = self._iz + self._vel_i_z * ez * dt
            self._iz = -imax if iz < -imax else (imax if iz > imax else iz)
        return (ax, ay, az)

    def _attitude_and_rates(
        self, s: RigidState, ax: float, ay: float, az: float, yaw_sp: float, yaw_rate_ff: float
    ) -> list[float]:
        mass = self._mass
        fx, fy = mass * ax, mass * ay
        fz = mass * (GRAVITY_MPS2 + az)
        if fz < self._f_z_min:
            fz = self._f_z_min
        f_xy = math.hypot(fx, fy)
        f_xy_max = fz * self._tan_tilt
        if f_xy > f_xy_max:
            fx, fy = fx * f_xy_max / f_xy, fy * f_xy_max / f_xy
        norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        b3x, b3y, b3z = fx / norm, fy / norm, fz / norm
        cx, cy = math.cos(yaw_sp), math.sin(yaw_sp)
        b2x, b2y, b2z = -b3z * cy, b3z * cx, b3x * cy - b3y * cx
        n2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / n2, b2y / n2, b2z / n2
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = s.rot
        # M = Rd^T R; the tilt error is the skew part of M (Lee et al. 2010).
        m21 = b3x * r1 + b3y * r4 + b3z * r7
        m12 = b2x * r2 + b2y * r5 + b2z * r8
        m02 = b1x * r2 + b1y * r5 + b1z * r8
        m20 = b3x * r0 + b3y * r3 + b3z * r6
        e_roll, e_pitch = 0.5 * (m21 - m12), 0.5 * (m02 - m20)
        e_yaw = (yaw_sp - math.atan2(r3, r0) + math.pi) % _TWO_PI - math.pi
        rmax, ymax = self._rate_max, self._yaw_rate_max
        wx = self._neg_att_p_tilt * e_roll
        wx = -rmax if wx < -rmax else (rmax if wx > rmax else wx)
        wy = self._neg_att_p_tilt * e_pitch
        wy = -rmax if wy < -rmax else (rmax if wy > rmax else wy)
        wz = self._att_p_yaw * e_yaw + yaw_rate_ff
        wz = -ymax if wz < -ymax else (ymax if wz > ymax else wz)
        p, q, rr = s.p, s.q, s.r
        tx = self._kx * (wx - p) + self._cx * q * rr
        ty = self._ky * (wy - q) + self._cy * rr * p
        tz = self._kz * (wz - rr) + self._cz * p * q
        thrust = fx * r2 + fy * r5 + fz * r8
        return self.mixer.motor_speeds(0.0 if thrust < 0.0 else thrust, tx, ty, tz)
