"""Quad-X mixer: collective thrust and body torques to motor speeds."""

from __future__ import annotations

import math

import numpy as np

from sitl.physics import SPIN_CCW, rotor_positions
from sitl.vehicle_models import VehicleModel


class Mixer:
    """Maps (thrust [N], torque x, y, z [N m; body FLU]) to four motor speeds [rpm].

    The allocation matrix is inverted once. When a motor would saturate, the
    yaw torque is given up first (tilt control keeps the vehicle flying), then
    the rotor thrusts are clipped.
    """

    def __init__(self, model: VehicleModel) -> None:
        self._kf = model.kf
        self._f_min = model.kf * model.idle_rpm**2
        self._f_max = model.kf * model.max_rpm**2
        k = model.km / model.kf
        alloc = np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [y for _, y in rotor_positions(model.arm_m)],
                [-x for x, _ in rotor_positions(model.arm_m)],
                [-s * k for s in SPIN_CCW],
            ]
        )
        inv = np.linalg.inv(alloc)
        self._inv: list[list[float]] = [[float(v) for v in row] for row in inv]

    @property
    def allocation_inverse(self) -> list[list[float]]:
        """Rows map (thrust [N], torque x, y, z [N m]) to each rotor's thrust [N]."""
        return [list(row) for row in self._inv]

    @property
    def thrust_bounds_n(self) -> tuple[float, float]:
        """Per-rotor thrust at idle and at full speed [N]."""
        return (self._f_min, self._f_max)

    def rotor_thrusts(self, thrust: float, tx: float, ty: float, tz: float) -> list[float]:
        """Per-rotor thrusts [N] within the motor limits."""
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3), (d0, d1, d2, d3) = self._inv
        f0 = a0 * thrust + a1 * tx + a2 * ty
        f1 = b0 * thrust + b1 * tx + b2 * ty
        f2 = c0 * thrust + c1 * tx + c2 * ty
        f3 = d0 * thrust + d1 * tx + d2 * ty
        y0, y1, y2, y3 = a3 * tz, b3 * tz, c3 * tz, d3 * tz
        lo, hi = self._f_min, self._f_max
        t0, t1, t2, t3 = f0 + y0, f1 + y1, f2 + y2, f3 + y3
        if lo <= t0 <= hi and lo <= t1 <= hi and lo <= t2 <= hi and lo <= t3 <= hi:
            return [t0, t1, t2, t3]  # no motor saturates: the whole yaw torque, nothing clipped
        scale = _yaw_scale(f0, y0, lo, hi, 1.0)
        scale = _yaw_scale(f1, y1, lo, hi, scale)
        scale = _yaw_scale(f2, y2, lo, hi, scale)
        scale = _yaw_scale(f3, y3, lo, hi, scale)
        f0, f1, f2, f3 = f0 + scale * y0, f1 + scale * y1, f2 + scale * y2, f3 + scale * y3
        return [
            lo if f0 < lo else (hi if f0 > hi else f0),
            lo if f1 < lo else (hi if f1 > hi else f1),
            lo if f2 < lo else (hi if f2 > hi else f2),
            lo if f3 < lo else (hi if f3 > hi else f3),
        ]

    def motor_speeds(self, thrust: float, tx: float, ty: float, tz: float) -> list[float]:
        """Motor speeds [rpm] producing the requested thrust and torques."""
        kf, sqrt = self._kf, math.sqrt
        f0, f1, f2, f3 = self.rotor_thrusts(thrust, tx, ty, tz)
        return [sqrt(f0 / kf), sqrt(f1 / kf), sqrt(f2 / kf), sqrt(f3 / kf)]


def _yaw_scale(base: float, yaw: float, lo: float, hi: float, scale: float) -> float:
    """`scale` lowered so that this rotor's thrust `base` + scale * `yaw` stays within
    [lo, hi] [N] if the yaw share alone would push it out (never below 0)."""
    if yaw > 0.0 and base + yaw > hi:
        k = (hi - base) / yaw
    elif yaw < 0.0 and base + yaw < lo:
        k = (lo - base) / yaw
    else:
        return scale
    k = k if k > 0.0 else 0.0
    return k if k < scale else scale
