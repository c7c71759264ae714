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
in FLU. The layout keeps the per-call numpy overhead, not the arithmetic, as
the cost: about 150 array operations per control step whatever the fleet size.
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


def _sqrt_controller(
    error: np.ndarray, kp: np.ndarray, accel: np.ndarray, linear: np.ndarray
) -> np.ndarray:
    """`sitl.autopilot.sqrt_controller` row-wise: gains and limits are (rows, 1) arrays."""
    mag = np.abs(error)
    far = np.copysign(np.sqrt((2.0 * accel) * np.maximum(mag - 0.5 * linear, 0.0)), error)
    return np.where(mag <= linear, kp * error, far)


def _wrap_pi(a: np.ndarray) -> np.ndarray:
    return np.mod(a + math.pi, 2.0 * math.pi) - math.pi


def _clamp(x: np.ndarray, bound: float) -> np.ndarray:
    return np.minimum(np.maximum(x, -bound), bound)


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
        g = model.gains
        self._tan_tilt = math.tan(model.limits.max_tilt_rad)
        self._a_max_xy = GRAVITY_MPS2 * self._tan_tilt
        self._ff_gain = min(1.0, dt / 0.05)
        lim = model.limits
        self._pos_kp = np.array([[g.pos_p_xy], [g.pos_p_z]])
        self._pos_accel = np.array([[lim.decel_xy_mps2], [0.5 * lim.max_accel_z_mps2]])
        self._pos_linear = self._pos_accel / (self._pos_kp * self._pos_kp)
        self._rate_max = np.array([[lim.max_rate_tilt_radps], [lim.max_rate_tilt_radps],
                                   [lim.max_rate_yaw_radps]])  # fmt: skip
        self._rate_gain = np.array([[model.ixx * g.rate_p_tilt], [model.iyy * g.rate_p_tilt],
                                    [model.izz * g.rate_p_yaw]])  # fmt: skip
        self._coupling = np.array([[model.izz - model.iyy], [model.ixx - model.izz],
                                   [model.iyy - model.ixx]])  # fmt: skip
        self._vel_p = np.array([[g.vel_p_xy], [g.vel_p_xy], [g.vel_p_z]])
        self._vel_i_dt = np.array([[g.vel_i_xy], [g.vel_i_xy], [g.vel_i_z]])
        mixer = Mixer(model)
        self._inv = np.array(mixer.allocation_inverse)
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
        """The targets `_pos_accel_n` and friends were derived from (repacked on change)."""
        self._pos_accel_n = self._pos_linear_n = np.zeros((2, n))
        self._slewed = False
        self._slew_step = np.zeros(n)
        self._slew_limited = np.zeros(n, dtype=bool)
        self._slew_all = False
        self._taper = min(1.0, dt / SLEW_TAPER_S)

    def reset(self, index: int | np.ndarray | slice, yaw: float | None = None) -> None:
        """Clear the integrators of vehicles `index`; hold `yaw` [rad] (None: current)."""
        self.integ[:, index] = 0.0
        self.yaw_sp[index] = math.nan if yaw is None else yaw
        self._has_prev[index] = False
        self._all_prev = False
        self._a_ff[:, index] = 0.0

    def update(self, s: np.ndarray, t: TargetArrays) -> np.ndarray:
        """One control step of every vehicle from its (18, N) state; (4, N) motor speeds [rpm]."""
        v_cmd = self._velocity_command(s, t)
        acc = self._acceleration_command(s, v_cmd)
        yaw_now = np.arctan2(s[12], s[9])
        sp = self.yaw_sp
        turned = np.where(t.has_yaw_rate, _wrap_pi(sp + t.yaw_rate * self.dt), sp)
        sp = np.where(np.isnan(sp), yaw_now, turned)
        self.yaw_sp = sp = np.where(np.isnan(t.yaw), sp, t.yaw)
        return self._attitude_and_rates(s, acc, sp, yaw_now, t.yaw_rate)

    def _limits(self, t: TargetArrays) -> None:
        """Per-vehicle braking and slew limits from the targets' WPNAV_ACCEL, once per packing
        (a fleet hands the same arrays over until a target changes)."""
        if t is self._limits_of:
            return
        self._limits_of = t
        accel = np.repeat(self._pos_accel, t.max_accel_xy.shape[0], axis=1)
        accel[0] = np.minimum(accel[0], t.max_accel_xy)
        self._pos_accel_n = accel
        self._pos_linear_n = accel / (self._pos_kp * self._pos_kp)
        self._slew_step = t.max_accel_xy * self.dt
        self._slew_limited = np.isfinite(self._slew_step)
        self._slewed = bool(self._slew_limited.any())
        self._slew_all = bool(self._slew_limited.all()) and self._taper < 1.0

    def _velocity_command(self, s: np.ndarray, t: TargetArrays) -> np.ndarray:
        lim = self.model.limits
        self._limits(t)
        e = t.position - s[0:3]
        err = np.empty((2, e.shape[1]))
        err[0] = dist = np.hypot(e[0], e[1])
        err[1] = e[2]
        speed = _sqrt_controller(err, self._pos_kp, self._pos_accel_n, self._pos_linear_n)
        speed *= t.has_position
        v = np.empty_like(e)
        v[0:2] = speed[0] * e[0:2] / np.maximum(dist, _TINY)
        v[0:2] *= dist > 1e-9
        v[2] = speed[1]
        v += t.velocity
        cap = np.minimum(lim.max_speed_xy_mps, t.max_speed_xy)
        v[0:2] *= np.minimum(cap / np.maximum(np.hypot(v[0], v[1]), _TINY), 1.0)
        if self._slewed:
            self._slew_xy(s, v)
        v[2] = np.minimum(np.maximum(v[2], -lim.max_descent_mps), lim.max_climb_mps)
        return v

    def _slew_xy(self, s: np.ndarray, v: np.ndarray) -> None:
        """`Autopilot._slew_xy` in place on the (3, N) velocity commands."""
        prev = self._v_prev[0:2] if self._all_prev else np.where(
            self._has_prev, self._v_prev[0:2], s[3:5])  # fmt: skip
        d = v[0:2] - prev
        k = np.minimum(self._slew_step / np.maximum(np.hypot(d[0], d[1]), _TINY), self._taper)
        if self._slew_all:  # every k < 1: each vehicle takes its limited step
            v[0:2] = prev + d * k
        else:
            v[0:2] = np.where(self._slew_limited & (k < 1.0), prev + d * k, v[0:2])

    def _acceleration_command(self, s: np.ndarray, v: np.ndarray) -> np.ndarray:
        m, g, lim = self.model, self.model.gains, self.model.limits
        e = v - s[3:6]
        speed = np.sqrt((v * v).sum(axis=0))
        k_drag = (m.drag_lin + m.drag_quad * speed) * (1.0 / m.mass_kg)
        a = self._vel_p * e + self.integ + k_drag * v + self._accel_feed_forward(v)
        k_xy = self._a_max_xy / np.maximum(np.hypot(a[0], a[1]), _TINY)
        sat_xy = k_xy < 1.0
        a[0:2] *= np.minimum(k_xy, 1.0)
        sat_z = np.abs(a[2]) > lim.max_accel_z_mps2
        a[2] = _clamp(a[2], lim.max_accel_z_mps2)
        stepped = _clamp(self.integ + self._vel_i_dt * e * self.dt, g.vel_i_max)
        stepped[0:2] = np.where(sat_xy, self.integ[0:2], stepped[0:2])
        stepped[2] = np.where(sat_z, self.integ[2], stepped[2])
        self.integ = stepped
        return a

    def _accel_feed_forward(self, v: np.ndarray) -> np.ndarray:
        """Low-passed derivative of the velocity command [m/s^2; ENU]."""
        a = self._a_ff
        moved = a + self._ff_gain * ((v - self._v_prev) * (1.0 / self.dt) - a)
        self._a_ff = moved if self._all_prev else np.where(self._has_prev, moved, a)
        self._v_prev = v.copy()
        self._has_prev[:] = True
        self._all_prev = True
        return self._a_ff

    def _attitude_and_rates(
        self, s: np.ndarray, acc: np.ndarray, yaw_sp: np.ndarray, yaw_now: np.ndarray,
        yaw_rate_ff: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        m, g = self.model, self.model.gains
        f = m.mass_kg * acc
        f[2] = np.maximum(m.mass_kg * (GRAVITY_MPS2 + acc[2]), 0.1 * m.weight_n)
        f_xy = np.maximum(np.hypot(f[0], f[1]), _TINY)
        f[0:2] *= np.minimum(f[2] * self._tan_tilt / f_xy, 1.0)
        b3 = f / np.sqrt((f * f).sum(axis=0))
        cx, cy = np.cos(yaw_sp), np.sin(yaw_sp)
        b2 = np.empty_like(b3)
        b2[0], b2[1], b2[2] = -b3[2] * cy, b3[2] * cx, b3[0] * cy - b3[1] * cx
        b2 /= np.sqrt((b2 * b2).sum(axis=0))
        b1 = b2[_NEXT] * b3[_AFTER] - b2[_AFTER] * b3[_NEXT]
        r = s[9:18]
        # M = Rd^T R; the tilt error is the skew part of M (Lee et al. 2010).
        m21 = (b3 * r[1::3]).sum(axis=0)
        m12 = (b2 * r[2::3]).sum(axis=0)
        m02 = (b1 * r[2::3]).sum(axis=0)
        m20 = (b3 * r[0::3]).sum(axis=0)
        w = np.empty_like(b3)
        w[0] = (-0.5 * g.att_p_tilt) * (m21 - m12)
        w[1] = (-0.5 * g.att_p_tilt) * (m02 - m20)
        w[2] = g.att_p_yaw * _wrap_pi(yaw_sp - yaw_now) + yaw_rate_ff
        w = np.minimum(np.maximum(w, -self._rate_max), self._rate_max)
        rates = s[6:9]
        # Body torques: rate error through the inertia, plus the gyroscopic coupling.
        u = np.empty((4, w.shape[1]))
        u[1:4] = self._rate_gain * (w - rates) + self._coupling * (rates[_NEXT] * rates[_AFTER])
        u[0] = np.maximum((f * r[2::3]).sum(axis=0), 0.0)
        return self._mix(u)

    def _mix(self, u: np.ndarray) -> np.ndarray:
        """`Mixer.motor_speeds` for every vehicle from (thrust, torques) rows: yaw given up
        first, then thrusts clipped."""
        inv, lo, hi = self._inv, self._f_lo, self._f_hi
        base = inv[:, 0:3] @ u[0:3]
        yaw = inv[:, 3:4] * u[3]
        total = base + yaw
        safe = np.where(yaw != 0.0, yaw, 1.0)
        cand = np.where((yaw > 0.0) & (total > hi), np.maximum(0.0, (hi - base) / safe), 1.0)
        cand = np.where((yaw < 0.0) & (total < lo), np.maximum(0.0, (lo - base) / safe), cand)
        scale = np.minimum(cand.min(axis=0), 1.0)
        return np.sqrt(np.minimum(np.maximum(base + scale * yaw, lo), hi) * (1.0 / self._kf))
