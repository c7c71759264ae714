"""Aerodynamic effects as small named functions (scalar maths, hot loop)."""

from __future__ import annotations

import math


def drag_force(
    vx: float, vy: float, vz: float, lin: float, quad: float
) -> tuple[float, float, float]:
    """Airframe drag opposing the velocity.

    Args:
        vx, vy, vz: Velocity relative to still air [m/s; world ENU].
        lin: Linear drag coefficient [N/(m/s)].
        quad: Quadratic drag coefficient [N/(m/s)^2].

    Returns:
        Drag force [N; world ENU]: -(lin + quad * |v|) * v.
    """
    k = lin + quad * math.sqrt(vx * vx + vy * vy + vz * vz)
    return (-k * vx, -k * vy, -k * vz)


def ground_effect(height_m: float, rotor_radius_m: float, max_gain: float = 1.5) -> float:
    """Thrust multiplier in ground effect (Cheeseman-Bennett).

    T_ige / T_oge = 1 / (1 - (R / 4h)^2), capped at `max_gain` close to the
    ground where the formula diverges.

    Args:
        height_m: Rotor height above the ground [m].
        rotor_radius_m: Propeller radius R [m].
        max_gain: Largest multiplier returned [-].
    """
    if height_m <= 0.0:
        return max_gain
    ratio = rotor_radius_m / (4.0 * height_m)
    if ratio >= 1.0:
        return max_gain
    return min(max_gain, 1.0 / (1.0 - ratio * ratio))
