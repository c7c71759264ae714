"""The server's side of the safety filter: its settings, and each vehicle's real limits.

The filter itself (`policies.safety`) is controller-agnostic; here it gets the
server's tick period and telemetry rate, and the braking limit of each
vehicle as the vehicle reports it (ArduCopter's WPNAV_ACCEL and WPNAV_SPEED,
in cm/s^2 and cm/s; PX4's MPC_ACC_HOR and MPC_XY_VEL_MAX; the autopilot
adapter names them), read once before the vehicle flies.
"""

from __future__ import annotations

from dataclasses import dataclass

from policies.safety import FilterConfig, SafetyFilter
from server.autopilots import LimitParams
from server.mavlink.params import ParamClient
from server.settings import Settings


@dataclass(frozen=True)
class VehicleLimits:
    """What the filter needs to know of one vehicle's flight envelope."""

    accel_mps2: float
    """Horizontal acceleration limit of guided velocity changes [m/s^2] (WPNAV_ACCEL)."""
    speed_mps: float
    """Horizontal speed limit [m/s] (WPNAV_SPEED)."""
    names: LimitParams = LimitParams("WPNAV_ACCEL", "WPNAV_SPEED", 0.01)

    def describe(self) -> str:
        return (f"{self.names.accel} {self.accel_mps2:g} m/s^2, {self.names.speed} "
                f"{self.speed_mps:g} m/s")


async def read_limits(params: ParamClient, sysid: int, names: LimitParams) -> VehicleLimits:
    """The vehicle's limits; `CommandError` when it does not answer or reports nonsense."""
    from server.mavlink.commands import CommandError

    accel = (await params.read(sysid, names.accel)).value * names.scale
    speed = (await params.read(sysid, names.speed)).value * names.scale
    if not (accel > 0.0 and speed > 0.0):
        raise CommandError(f"vehicle {sysid}: {names.accel} {accel:g}, {names.speed} "
                           f"{speed:g} are not positive")
    return VehicleLimits(accel, speed, names)


def make_safety_filter(settings: Settings) -> SafetyFilter:
    """The filter for the server's near-miss distance, tick period and telemetry rate."""
    extra: dict[str, float] = {
        "tick_s": 1.0 / settings.control_hz,
        "latency_s": 1.0 / settings.telemetry_hz + settings.safety_latency_s,
    }
    if settings.safety_margin_m is not None:
        extra["margin_m"] = settings.safety_margin_m
    return SafetyFilter(FilterConfig.for_near_miss(settings.near_miss_m, **extra))
