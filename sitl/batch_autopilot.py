"""The cascaded controller of `sitl.autopilot`, vectorised over a fleet.

One `BatchAutopilot` holds the controller state of N vehicles of one airframe
as numpy arrays and runs the whole cascade (position -> velocity -> tilt ->
body rates -> mixer) for all of them with one array operation per line of
the scalar `Autopilot`. It is the same arithmetic in the same order, so the
motor commands equal the per-vehicle controller's to rounding (a test holds
them together on random states); per vehicle it costs a fraction of the
scalar loop from a handful of vehicles up.

States and targets come in as arrays (`state_matrix`, `TargetArrays`), one
column per vehicle, every field in the simulator's ENU world frame, body rates
in FLU. At fleet sizes the per-call numpy overhead, not the arithmetic, is
the cost, so the cascade is written in as few array operations as it can be
(about 100 per control step whatever the fleet size): the x/y/z rows are
stacked, limits derived from the targets are cached per packing, the tilt
error and the collective thrust come from one product with the rotation
matrices, and the mixer's saturation branch runs only when a motor saturates.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain

import numpy as np

from sitl.autopilot import SLEW_TAPER_S, Target
from sitl.mixer import Mixer
from sitl.physics import RigidState
from sitl.vehicle_models import GRAVITY_MPS2, VehicleModel

STATE_ROWS = 18
"""Rows of a state matrix: x y z, vx vy vz, p q r, then the 9 rotation entries (row-major)."""
_ZERO3 = (0.0, 0.0, 0.0)
_NEXT = [1, 2, 0]
_AFTER = [2, 0, 1]
"""Row orders for cross products: (a x b) = a[_NEXT] b[_AFTER] - a[_AFTER] b[_NEXT]."""
_TINY = 1e-300
"""Guards divisions whose result the cascade then discards (as the scalar code's branches)."""


def state_matrix(states: Sequence[RigidState]) -> np.ndarray:
    """Stack live vehicle states into an (18, N) array, one column per vehicle."""
    flat = chain.from_iterable(
        (s.x, s.y, s.z, s.vx, s.vy, s.vz, s.p, s.q, s.r, *s.rot) for s in states
    )
    n = len(states)
    return np.fromiter(flat, dtype=float, count=n * STATE_ROWS).reshape(n, STATE_ROWS).T.copy()


@dataclass
class TargetArrays:
    """N targets as arrays, with a flag where the scalar `Target` has None."""

    position: np.ndarray
    """(3, N) position set-points [m; ENU]; 0 where absent."""
    has_position: np.ndarray
    """(N,) 1.0 where a position is set, else 0.0."""
    velocity: np.ndarray
    """(3, N) velocity set-points or feed-forward [m/s; ENU]; 0 where absent."""
    yaw: np.ndarray
    """(N,) headings [rad; counter-clockwise from east]; NaN where absent."""
    yaw_rate: np.ndarray
    """(N,) heading rates [rad/s]; 0 where absent."""
    has_yaw_rate: np.ndarray
    """(N,) True where a heading rate is set."""
    max_speed_xy: np.ndarray
    """(N,) horizontal speed caps [m/s]; inf: the model's own."""
    max_accel_xy: np.ndarray
    """(N,) horizontal acceleration limits [m/s^2]; inf: none."""

    @classmethod
    def from_targets(cls, targets: Sequence[Target]) -> TargetArrays:
        """Pack scalar targets (one Python pass, then one array)."""
        nan, inf = math.nan, math.inf
        rows = [
            (
                *(_ZERO3 if t.position is None else t.position),
                *(_ZERO3 if t.velocity is None else t.velocity),
                0.0 if t.position is None else 1.0,
                nan if t.yaw is None else t.yaw,
                0.0 if t.yaw_rate is None else t.yaw_rate,
                0.0 if t.yaw_rate is None else 1.0,
                inf if t.max_speed_xy is None else t.max_speed_xy,
                inf if t.max_accel_xy is None else t.max_accel_xy,
            )
            for t in targets
        ]
        a = np.array(rows, dtype=float).reshape(len(targets), 12).T.copy()
        return cls(a[0:3], a[6], a[3:6], a[7], a[8], a[9] > 0.0, a[10], a[11])


def _scalar(x: float) -> np.ndarray:
    """A 0-d array: numpy takes it about twice as fast as a Python float in an operation."""
    return np.array(float(x))


class _Full:
    """Constant columns repeated to (rows, n): same-shape operations skip broadcasting."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __call__(self, column: object, rows: int | None = None) -> np.ndarray:
        c = np.asarray(column, dtype=float).reshape(-1, 1)
        return np.repeat(c, self.n, axis=1) if rows is None else np.repeat(c[:rows], self.n, 1)


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    return np.mod(a + math.pi, 2.0 * math.pi) - math.pi


class BatchAutopilot:
    """The cascaded controller of N vehicles of one airframe.

    Args:
        model: Airframe, gains and limits (shared by every vehicle).
        n: Number of vehicles.
        dt: Control period [s].
    """

    def __init__(self, model: VehicleModel, n: int, dt: float) -> None:
        self.model = model
        self.n = n
        self.dt = dt
        g, lim = model.gains, model.limits
        self._tan_tilt = math.tan(lim.max_tilt_rad)
        self._a_max_xy = GRAVITY_MPS2 * self._tan_tilt
        self._ff_gain = min(1.0, dt / 0.05)
        self._taper = min(1.0, dt / SLEW_TAPER_S)
        self._taper_0d = _scalar(self._taper)
        full = _Full(n)
        self._pos_kp = np.array([[g.pos_p_xy], [g.pos_p_z]])
        self._pos_kp_n = full(self._pos_kp)
        self._pos_accel = np.array([[lim.decel_xy_mps2], [0.5 * lim.max_accel_z_mps2]])
        self._rate_max = np.array([[lim.max_rate_tilt_radps], [lim.max_rate_tilt_radps],
                                   [lim.max_rate_yaw_radps]])  # fmt: skip
        self._rate_max = full(self._rate_max)
        self._rate_min = -self._rate_max
        self._rate_gain = full([model.ixx * g.rate_p_tilt, model.iyy * g.rate_p_tilt,
                                model.izz * g.rate_p_yaw])  # fmt: skip
        self._coupling = full([model.izz - model.iyy, model.ixx - model.izz,
                               model.iyy - model.ixx])  # fmt: skip
        self._vel_p = full([g.vel_p_xy, g.vel_p_xy, g.vel_p_z])
        self._vel_i_dt = full([g.vel_i_xy * dt, g.vel_i_xy * dt, g.vel_i_z * dt])
        self._i_max = _scalar(g.vel_i_max)
        self._i_min = _scalar(-g.vel_i_max)
        self._tilt_gain = _scalar(-0.5 * g.att_p_tilt)
        self._yaw_gain = _scalar(g.att_p_yaw)
        self._az_max = _scalar(lim.max_accel_z_mps2)
        self._az_min = _scalar(-lim.max_accel_z_mps2)
        self._climb = _scalar(lim.max_climb_mps)
        self._descent = _scalar(-lim.max_descent_mps)
        self._drag_lin = _scalar(model.drag_lin / model.mass_kg)
        self._drag_quad = _scalar(model.drag_quad / model.mass_kg)
        self._mass = _scalar(model.mass_kg)
        self._weight = _scalar(model.mass_kg * GRAVITY_MPS2)
        self._f_z_min = _scalar(0.1 * model.weight_n)
        self._tan = _scalar(self._tan_tilt)
        self._a_max = _scalar(self._a_max_xy)
        self._inv_dt = _scalar(1.0 / dt)
        self._ff_k = _scalar(self._ff_gain)
        self._one, self._zero, self._tiny = _scalar(1.0), _scalar(0.0), _scalar(_TINY)
        mixer = Mixer(model)
        inv = np.array(mixer.allocation_inverse)
        self._inv_thrust = full(inv[:, 0:1], rows=4)
        self._inv_tilt = inv[:, 1:3].copy()
        self._inv_yaw = full(inv[:, 3:4], rows=4)
        self._inv_kf = _scalar(1.0 / model.kf)
        self._f_lo, self._f_hi = mixer.thrust_bounds_n
        self._kf = model.kf
        self.integ = np.zeros((3, n))
        """Velocity-loop integrators [m/s^2; ENU], one column per vehicle."""
        self.yaw_sp = np.full(n, math.nan)
        """Held headings [rad]; NaN: take the current heading at the next update."""
        self._v_prev = np.zeros((3, n))
        self._has_prev = np.zeros(n, dtype=bool)
        self._all_prev = False
        """Every vehicle has a previous command (no reset since the last update): the
        per-vehicle selections in between can be skipped."""
        self._a_ff = np.zeros((3, n))
        self._limits_of: TargetArrays | None = None
        """The targets the cached limits below were derived from (repacked on change)."""
        self._two_accel_n = self._half_linear_n = self._pos_linear_n = np.zeros((2, n))
        self._cap_n = np.zeros(n)
        self._has_position2 = np.zeros((2, n))
        self._slewed = False
        self._slew_step = np.zeros(n)
        self._slew_limited = np.zeros(n, dtype=bool)
        self._slew_all = False
        self._yaw_set = np.zeros(n, dtype=bool)
        self._yaw_all = self._yaw_any = False
        self._any_yaw_rate = False
        self._held = np.zeros((3, n), dtype=bool)
        self._yaw_unset = True
        """Some held heading may be NaN (taken from the vehicle at the next update)."""
        self._frame = np.empty((4, 3, n))
        """Rows b1, b2, b3 of the desired attitude (R_d^T) and the force, per vehicle."""

    def reset(self, index: int | np.ndarray | slice, yaw: float | None = None) -> None:
        """Clear the integrators of vehicles `index`; hold `yaw` [rad] (None: current)."""
        self.integ[:, index] = 0.0
        self.yaw_sp[index] = math.nan if yaw is None else yaw
        self._has_prev[index] = False
        self._all_prev = False
        self._yaw_unset = self._yaw_unset or yaw is None
        self._a_ff[:, index] = 0.0

    def update(self, s: np.ndarray, t: TargetArrays) -> np.ndarray:
        """One control step of every vehicle from its (18, N) state; (4, N) motor speeds [rpm]."""
        self._limits(t)
        v_cmd = self._velocity_command(s, t)
        acc = self._acceleration_command(s, v_cmd)
        yaw_now = np.arctan2(s[12], s[9])
        sp = self.yaw_sp
        if self._any_yaw_rate:
            sp = np.where(t.has_yaw_rate, _wrap_pi(sp + t.yaw_rate * self.dt), sp)
        if self._yaw_unset:
            sp = np.where(np.isnan(sp), yaw_now, sp)
            self._yaw_unset = False
        if self._yaw_all:
            sp = t.yaw.copy()
        elif self._yaw_any:
            sp = np.where(self._yaw_set, t.yaw, sp)
        self.yaw_sp = sp
        return self._attitude_and_rates(s, acc, sp, yaw_now, t.yaw_rate)

    def _limits(self, t: TargetArrays) -> None:
        """Per-vehicle braking, speed and slew limits from the targets, once per packing
        (a fleet hands the same arrays over until a target changes)."""
        if t is self._limits_of:
            return
        self._limits_of = t
        lim = self.model.limits
        accel = np.repeat(self._pos_accel, t.max_accel_xy.shape[0], axis=1)
        accel[0] = np.minimum(accel[0], t.max_accel_xy)
        self._pos_linear_n = linear = accel / (self._pos_kp * self._pos_kp)
        self._two_accel_n = 2.0 * accel
        self._has_position2 = np.repeat(t.has_position[None, :], 2, axis=0)
        self._half_linear_n = 0.5 * linear
        self._cap_n = np.minimum(lim.max_speed_xy_mps, t.max_speed_xy)
        self._slew_step = t.max_accel_xy * self.dt
        self._slew_limited = np.isfinite(self._slew_step)
        self._slewed = bool(self._slew_limited.any())
        self._slew_all = bool(self._slew_limited.all()) and self._taper < 1.0
        self._yaw_set = ~np.isnan(t.yaw)
        self._yaw_all = bool(self._yaw_set.all())
        self._yaw_any = bool(self._yaw_set.any())
        self._any_yaw_rate = bool(t.has_yaw_rate.any())

    def _velocity_command(self, s: np.ndarray, t: TargetArrays) -> np.ndarray:
        e = t.position - s[0:3]
        dist = np.hypot(e[0], e[1])
        # The square-root law on the horizontal distance and the vertical error at once.
        mag = np.abs(e[1:3])
        mag[0] = dist
        far = mag - self._half_linear_n
        np.maximum(far, self._zero, out=far)
        far *= self._two_accel_n
        np.sqrt(far, out=far)
        speed = np.where(mag <= self._pos_linear_n, self._pos_kp_n * mag, far)
        speed *= self._has_position2
        v = np.empty_like(e)
        k = speed[0] / np.where(dist > 1e-9, dist, math.inf)
        np.multiply(e[0], k, out=v[0])
        np.multiply(e[1], k, out=v[1])
        np.copysign(speed[1], e[2], out=v[2])
        v += t.velocity
        k = self._cap_n / np.maximum(np.hypot(v[0], v[1]), self._tiny)
        np.minimum(k, self._one, out=k)
        v[0] *= k
        v[1] *= k
        if self._slewed:
            self._slew_xy(s, v)
        vz = v[2]
        np.maximum(vz, self._descent, out=vz)
        np.minimum(vz, self._climb, out=vz)
        return v

    def _slew_xy(self, s: np.ndarray, v: np.ndarray) -> None:
        """`Autopilot._slew_xy` in place on the (3, N) velocity commands."""
        prev = self._v_prev[0:2] if self._all_prev else np.where(
            self._has_prev, self._v_prev[0:2], s[3:5])  # fmt: skip
        d = v[0:2] - prev
        k = self._slew_step / np.maximum(np.hypot(d[0], d[1]), self._tiny)
        np.minimum(k, self._taper_0d, out=k)
        if self._slew_all:  # every k < 1: each vehicle takes its limited step
            np.multiply(d[0], k, out=v[0])
            np.multiply(d[1], k, out=v[1])
            v[0:2] += prev
        else:
            v[0:2] = np.where(self._slew_limited & (k < 1.0), prev + d * k, v[0:2])

    def _acceleration_command(self, s: np.ndarray, v: np.ndarray) -> np.ndarray:
        e = v - s[3:6]
        speed = np.hypot(np.hypot(v[0], v[1]), v[2])
        speed *= self._drag_quad
        speed += self._drag_lin  # k_drag: the model's own drag at the commanded velocity
        a = self._vel_p * e
        a += self.integ
        a += speed * v
        a += self._accel_feed_forward(v)
        k_xy = self._a_max / np.maximum(np.hypot(a[0], a[1]), self._tiny)
        held = self._held  # the integrators that saturation holds (conditional integration)
        np.less(k_xy, self._one, out=held[0])
        held[1] = held[0]
        np.minimum(k_xy, self._one, out=k_xy)
        a[0] *= k_xy
        a[1] *= k_xy
        az = a[2]
        np.greater(np.abs(az), self._az_max, out=held[2])
        np.maximum(az, self._az_min, out=az)
        np.minimum(az, self._az_max, out=az)
        # A held integrator takes no step; the clamp leaves it as it was (it is within it).
        stepped = self._vel_i_dt * e
        np.logical_not(held, out=held)
        stepped *= held
        stepped += self.integ
        np.maximum(stepped, self._i_min, out=stepped)
        np.minimum(stepped, self._i_max, out=stepped)
        self.integ = stepped
        return a

    def _accel_feed_forward(self, v: np.ndarray) -> np.ndarray:
        """Low-passed derivative of the velocity command [m/s^2; ENU]."""
        a = self._a_ff
        moved = v - self._v_prev
        moved *= self._inv_dt
        moved -= a
        moved *= self._ff_k
        moved += a
        self._a_ff = moved if self._all_prev else np.where(self._has_prev, moved, a)
        self._v_prev = v  # not changed after this step's cascade
        if not self._all_prev:
            self._has_prev[:] = True
            self._all_prev = True
        return self._a_ff

    def _attitude_and_rates(
        self, s: np.ndarray, acc: np.ndarray, yaw_sp: np.ndarray, yaw_now: np.ndarray,
        yaw_rate_ff: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        frame = self._frame
        b1, b2, b3, f = frame[0], frame[1], frame[2], frame[3]
        np.multiply(acc, self._mass, out=f)
        fx, fy, fz = f[0], f[1], f[2]
        fz += self._weight
        np.maximum(fz, self._f_z_min, out=fz)
        k = fz * self._tan
        k /= np.maximum(np.hypot(fx, fy), self._tiny)
        np.minimum(k, self._one, out=k)
        fx *= k
        fy *= k
        np.divide(f, np.hypot(np.hypot(fx, fy), fz), out=b3)
        cx, cy = np.cos(yaw_sp), np.sin(yaw_sp)
        # b2 = b3 x (cos yaw, sin yaw, 0), normalised: its horizontal part has length |b3z|.
        x3, y3, z3 = b3[0], b3[1], b3[2]
        x2, y2, z2 = b2[0], b2[1], b2[2]
        np.multiply(z3, cy, out=x2)
        np.negative(x2, out=x2)
        np.multiply(z3, cx, out=y2)
        np.subtract(x3 * cy, y3 * cx, out=z2)
        b2 /= np.hypot(z3, z2)
        np.subtract(y2 * z3, z2 * y3, out=b1[0])
        np.subtract(z2 * x3, x2 * z3, out=b1[1])
        np.subtract(x2 * y3, y2 * x3, out=b1[2])
        # Rows of R_d^T and the force against the columns of R: M = R_d^T R (Lee et al.
        # 2010; the tilt error is its skew part), and the collective thrust f . R e3.
        prod = np.einsum("kin,ijn->kjn", frame, s[9:18].reshape(3, 3, -1))
        w = np.empty((3, prod.shape[2]))
        np.subtract(prod[2, 1], prod[1, 2], out=w[0])
        np.subtract(prod[0, 2], prod[2, 0], out=w[1])
        w[0:2] *= self._tilt_gain
        np.multiply(_wrap_pi(yaw_sp - yaw_now), self._yaw_gain, out=w[2])
        w[2] += yaw_rate_ff
        np.maximum(w, self._rate_min, out=w)
        np.minimum(w, self._rate_max, out=w)
        rates = s[6:9]
        p, q, r = rates[0], rates[1], rates[2]
        # Body torques: rate error through the inertia, plus the gyroscopic coupling.
        w -= rates
        w *= self._rate_gain
        pqr = np.empty_like(w)
        np.multiply(q, r, out=pqr[0])
        np.multiply(r, p, out=pqr[1])
        np.multiply(p, q, out=pqr[2])
        pqr *= self._coupling
        w += pqr
        thrust = prod[3, 2]
        np.maximum(thrust, self._zero, out=thrust)
        return self._mix(thrust, w)

    def _mix(self, thrust: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """`Mixer.motor_speeds` for every vehicle from thrusts (N,) and torques (3, N): yaw
        given up first, then thrusts clipped."""
        lo, hi = self._f_lo, self._f_hi
        base = self._inv_thrust * thrust
        base += self._inv_tilt @ torque[0:2]
        yaw = self._inv_yaw * torque[2]
        total = base + yaw
        if total.min() >= lo and total.max() <= hi:  # no motor saturates: nothing to give up
            total *= self._inv_kf
            return np.sqrt(total, out=total)
        # A rotor that the yaw share pushes past the limit on its side caps the share kept
        # (at least 0): (limit - base) / yaw where (total - limit) * yaw > 0.
        limit = np.where(yaw > 0.0, hi, lo)
        past = total - limit
        past *= yaw
        share = np.ones_like(base)
        np.divide(limit - base, yaw, out=share, where=past > 0.0)
        np.maximum(share, self._zero, out=share)
        base += share.min(axis=0) * yaw
        np.maximum(base, lo, out=base)
        np.minimum(base, hi, out=base)
        base *= self._inv_kf
        return np.sqrt(base, out=base)
