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
        inv = self._inv
        base = [row[0] * thrust + row[1] * tx + row[2] * ty for row in inv]
        yaw = [row[3] * tz for row in inv]
        lo, hi = self._f_min, self._f_max
        scale = 1.0
        for b, y in zip(base, yaw, strict=True):
            if y > 0.0 and b + y > hi:
                scale = min(scale, max(0.0, (hi - b) / y))
            elif y < 0.0 and b + y < lo:
                scale = min(scale, max(0.0, (lo - b) / y))
        out = []
        for b, y in zip(base, yaw, strict=True):
            f = b + scale * y
            out.append(lo if f < lo else (hi if f > hi else f))
        return out

    def motor_speeds(self, thrust: float, tx: float, ty: float, tz: float) -> list[float]:
        """Motor speeds [rpm] producing the requested thrust and torques."""
        kf = self._kf
        return [math.sqrt(f / kf) for f in self.rotor_thrusts(thrust, tx, ty, tz)]
