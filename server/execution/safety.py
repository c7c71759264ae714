"""The server's side of the safety filter: its settings, and each vehicle's real limits.

The filter itself (`policies.safety`) is controller-agnostic; here it gets the
server's tick period and telemetry rate, and the braking limit of each
vehicle as the vehicle reports it (ArduCopter's WPNAV_ACCEL and WPNAV_SPEED,
in cm/s^2 and cm/s), read once before the vehicle flies.
"""

from __future__ import annotations

from dataclasses import dataclass

from policies.safety import FilterConfig, SafetyFilter
from server.mavlink.params import ParamClient
from server.settings import Settings

CM = 0.01
"""ArduCopter's WPNAV parameters are in centimetres."""


@dataclass(frozen=True)
class VehicleLimits:
    """What the filter needs to know of one vehicle's flight envelope."""

    accel_mps2: float
    """Horizontal acceleration limit of guided velocity changes [m/s^2] (WPNAV_ACCEL)."""
    speed_mps: float
    """Horizontal speed limit [m/s] (WPNAV_SPEED)."""

    def describe(self) -> str:
        return f"WPNAV_ACCEL {self.accel_mps2:g} m/s^2, WPNAV_SPEED {self.speed_mps:g} m/s"


async def read_limits(params: ParamClient, sysid: int) -> VehicleLimits:
    """The vehicle's limits; `CommandError` when it does not answer or reports nonsense."""
    from server.mavlink.commands import CommandError

    accel = (await params.read(sysid, "WPNAV_ACCEL")).value * CM
    speed = (await params.read(sysid, "WPNAV_SPEED")).value * CM
    if not (accel > 0.0 and speed > 0.0):
        raise CommandError(f"vehicle {sysid}: WPNAV_ACCEL {accel:g}, WPNAV_SPEED {speed:g} "
                           "are not positive")
    return VehicleLimits(accel, speed)


def make_safety_filter(settings: Settings) -> SafetyFilter:
    """The filter for the server's near-miss distance, tick period and telemetry rate."""
    extra: dict[str, float] = {
        "tick_s": 1.0 / settings.control_hz,
        "latency_s": 1.0 / settings.telemetry_hz + settings.safety_latency_s,
    }
    if settings.safety_margin_m is not None:
        extra["margin_m"] = settings.safety_margin_m
    return SafetyFilter(FilterConfig.for_near_miss(settings.near_miss_m, **extra))
