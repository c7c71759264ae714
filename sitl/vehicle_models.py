"""Vehicle models: frozen parameter sets for the simulated quadrotors.

A model is data only. Physics (`sitl.physics`) reads the rigid-body and rotor
parameters, the onboard controller (`sitl.autopilot`) reads the gains and
limits, the battery model reads the battery block. Motor speeds are in RPM
throughout, so the thrust and torque coefficients are per RPM squared, as in
the Crazyflie identification the nano model comes from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

GRAVITY_MPS2 = 9.81
"""Standard gravity [m/s^2]."""


@dataclass(frozen=True)
class AutopilotGains:
    """Gains of the cascaded controller (all loops run at the control rate).

    Each gain is in "output per unit error" of its own loop, so a gain set is
    mass- and inertia-free and carries over between airframes of similar
    agility.
    """

    pos_p_xy: float = 1.0
    """Horizontal position gain [(m/s)/m]."""
    pos_p_z: float = 1.2
    """Vertical position gain [(m/s)/m]."""
    vel_p_xy: float = 2.2
    """Horizontal velocity gain [(m/s^2)/(m/s)]."""
    vel_i_xy: float = 0.6
    """Horizontal velocity integral gain [(m/s^2)/m]."""
    vel_p_z: float = 4.0
    """Vertical velocity gain [(m/s^2)/(m/s)]."""
    vel_i_z: float = 2.0
    """Vertical velocity integral gain [(m/s^2)/m]."""
    vel_i_max: float = 2.0
    """Anti-windup bound of each velocity integrator [m/s^2]."""
    att_p_tilt: float = 7.0
    """Roll/pitch attitude gain [(rad/s)/rad]."""
    att_p_yaw: float = 2.5
    """Yaw attitude gain [(rad/s)/rad]."""
    rate_p_tilt: float = 22.0
    """Roll/pitch rate gain [(rad/s^2)/(rad/s)]."""
    rate_p_yaw: float = 8.0
    """Yaw rate gain [(rad/s^2)/(rad/s)]."""


@dataclass(frozen=True)
class AutopilotLimits:
    """Envelope the controller keeps the vehicle inside."""

    max_tilt_rad: float = math.radians(35.0)
    """Largest commanded tilt from vertical [rad]."""
    max_speed_xy_mps: float = 12.0
    """Largest commanded horizontal ground speed [m/s]."""
    max_climb_mps: float = 3.0
    """Largest commanded climb rate [m/s]."""
    max_descent_mps: float = 2.0
    """Largest commanded descent rate [m/s]."""
    max_accel_z_mps2: float = 4.0
    """Largest commanded vertical acceleration [m/s^2]."""
    decel_xy_mps2: float = 3.0
    """Horizontal deceleration the position loop plans its approach with [m/s^2]."""
    max_rate_tilt_radps: float = math.radians(220.0)
    """Largest commanded roll/pitch body rate [rad/s]."""
    max_rate_yaw_radps: float = math.radians(90.0)
    """Largest commanded yaw body rate [rad/s]."""


@dataclass(frozen=True)
class BatteryModel:
    """A lumped battery: capacity, cell count and hover current."""

    cells: int
    """Series cell count (4S LiPo -> 4)."""
    capacity_mah: float
    """Usable capacity [mAh]."""
    hover_current_a: float
    """Current drawn in hover [A]; other thrusts scale it by (T/T_hover)^1.5."""
    idle_current_a: float = 0.3
    """Current drawn by the electronics when the motors are stopped [A]."""
    internal_resistance_ohm: float = 0.02
    """Pack resistance for voltage sag under load [ohm]."""


@dataclass(frozen=True)
class VehicleModel:
    """Every parameter of one airframe: rigid body, rotors, drag, controller."""

    name: str
    mass_kg: float
    """Take-off mass [kg]."""
    arm_m: float
    """Distance from the centre of mass to each rotor axis [m]; X layout."""
    ixx: float
    """Roll moment of inertia [kg m^2], body FLU axes."""
    iyy: float
    """Pitch moment of inertia [kg m^2]."""
    izz: float
    """Yaw moment of inertia [kg m^2]."""
    kf: float
    """Rotor thrust coefficient [N/rpm^2]: F = kf * w^2."""
    km: float
    """Rotor drag-torque coefficient [N m/rpm^2]: Q = km * w^2."""
    max_rpm: float
    """Largest motor speed [rpm]."""
    idle_rpm: float
    """Motor speed when armed and idling on the ground [rpm]."""
    motor_tau_s: float
    """First-order motor time constant [s]."""
    drag_lin: float
    """Linear drag coefficient [N/(m/s)], world frame."""
    drag_quad: float
    """Quadratic drag coefficient [N/(m/s)^2], world frame."""
    rotor_radius_m: float
    """Propeller radius [m], for ground effect."""
    half_extents_m: tuple[float, float, float]
    """Half sizes of the collision box [m], body FLU."""
    battery: BatteryModel
    gains: AutopilotGains = field(default_factory=AutopilotGains)
    limits: AutopilotLimits = field(default_factory=AutopilotLimits)

    @property
    def weight_n(self) -> float:
        """Weight [N]."""
        return self.mass_kg * GRAVITY_MPS2

    @property
    def max_thrust_n(self) -> float:
        """Total thrust with all motors at full speed [N]."""
        return 4.0 * self.kf * self.max_rpm**2

    @property
    def thrust_to_weight(self) -> float:
        """Full-throttle thrust over weight [-]."""
        return self.max_thrust_n / self.weight_n

    @property
    def hover_rpm(self) -> float:
        """Motor speed that holds the vehicle in hover [rpm]."""
        return math.sqrt(self.weight_n / (4.0 * self.kf))

    @property
    def com_height_m(self) -> float:
        """Height of the centre of mass above the ground when landed [m]."""
        return self.half_extents_m[2]


def _max_rpm(mass_kg: float, kf: float, thrust_to_weight: float) -> float:
    return math.sqrt(thrust_to_weight * mass_kg * GRAVITY_MPS2 / (4.0 * kf))


QUAD_1500 = VehicleModel(
    name="quad",
    mass_kg=1.5,
    arm_m=0.225,
    ixx=0.029,
    iyy=0.029,
    izz=0.055,
    kf=6.674e-8,
    km=1.07e-9,
    max_rpm=_max_rpm(1.5, 6.674e-8, 2.0),
    idle_rpm=1500.0,
    motor_tau_s=0.03,
    drag_lin=0.10,
    drag_quad=0.035,
    rotor_radius_m=0.127,
    half_extents_m=(0.20, 0.20, 0.06),
    battery=BatteryModel(cells=4, capacity_mah=5000.0, hover_current_a=14.0),
)
"""A ~1.5 kg X-quad (10-inch props, 4S): thrust-to-weight 2, up to 12 m/s."""

NANO = VehicleModel(
    name="nano",
    mass_kg=0.027,
    arm_m=0.0397,
    ixx=1.4e-5,
    iyy=1.4e-5,
    izz=2.17e-5,
    kf=3.16e-10,
    km=7.94e-12,
    max_rpm=_max_rpm(0.027, 3.16e-10, 2.25),
    idle_rpm=4000.0,
    motor_tau_s=0.015,
    drag_lin=0.003,
    drag_quad=0.0015,
    rotor_radius_m=0.023,
    half_extents_m=(0.046, 0.046, 0.015),
    battery=BatteryModel(
        cells=1,
        capacity_mah=250.0,
        hover_current_a=2.0,
        idle_current_a=0.05,
        internal_resistance_ohm=0.1,
    ),
    limits=AutopilotLimits(
        max_tilt_rad=math.radians(30.0),
        max_speed_xy_mps=6.0,
        max_climb_mps=2.0,
        max_descent_mps=1.5,
        decel_xy_mps2=2.5,
    ),
)
"""A Crazyflie 2.x class nano quad (27 g): thrust-to-weight 2.25, up to 6 m/s."""

MODELS: dict[str, VehicleModel] = {"quad": QUAD_1500, "nano": NANO}
"""Registry of the models by the name the command line uses."""
