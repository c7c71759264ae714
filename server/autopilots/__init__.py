"""Autopilot adapters: what differs between ArduPilot and PX4 for the server, and nothing else.

The server speaks one vocabulary of *roles*, ArduPilot's mode names: ``GUIDED``
(the server flies the vehicle with set-points), ``LOITER`` (hold where it is),
``LAND``, ``RTL``, ``AUTO``, ... Each adapter turns a vehicle's HEARTBEAT into its
native mode name and the role it plays, a role into the DO_SET_MODE that enters it,
and says how the vehicle must be prepared for it: PX4 enters OFFBOARD (the GUIDED
role) only while set-points stream, and takes off in AUTO.TAKEOFF. It also names
the ground-station failsafe's parameters and encodes parameter values.

The adapter of a vehicle is chosen from its heartbeat's ``autopilot`` field
(:func:`adapter_for`); a third autopilot is one more module and one more entry in
:data:`ADAPTERS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink2


@dataclass(frozen=True)
class FailsafeParams:
    """The ground-station failsafe of one autopilot, as parameters the server writes."""

    watched: str | None
    """The parameter naming the ground station watched (None: any ground station counts)."""
    action: str
    """The parameter of the action, and..."""
    actions: dict[str, int]
    """...its value per setting ("rtl", "land")."""
    timeout: str
    """The parameter of the timeout [s of the vehicle's clock]..."""
    timeout_range_s: tuple[float, float]
    """...and its range."""

    @property
    def names(self) -> tuple[str, ...]:
        """Every parameter written, the watched one first."""
        return (*([self.watched] if self.watched else []), self.action, self.timeout)


@dataclass(frozen=True)
class LimitParams:
    """The flight-envelope parameters the safety filter reads, and their scale to SI."""

    accel: str
    """Horizontal acceleration limit of guided flight..."""
    speed: str
    """...and its horizontal speed cap."""
    scale: float = 1.0
    """Multiplier to m/s^2 and m/s (ArduPilot's are in centimetres)."""


class Autopilot(Protocol):
    """What the server needs to know of one autopilot family."""

    name: str
    """Short name, as the API shows it ("ardupilot", "px4")."""
    failsafe: FailsafeParams
    limits: LimitParams
    """What the safety filter reads of the vehicle's braking and speed."""
    setpoints_before_guided: bool
    """The GUIDED role is entered only while set-points stream (PX4's OFFBOARD)."""
    takeoff_role: str
    """The role a vehicle is put in before it arms and takes off."""

    def modes(self, msg: mavlink2.MAVLink_message) -> tuple[str, str]:
        """(role, native mode name) of a HEARTBEAT."""
        ...

    def mode_params(self, role: str) -> tuple[float, float, float]:
        """DO_SET_MODE's params 1-3 that enter ``role``; KeyError if it has none."""
        ...

    def takeoff_param7(self, altitude_m: float, home_amsl_m: float | None) -> float:
        """NAV_TAKEOFF's param 7 for a take-off to ``altitude_m`` above home."""
        ...

    def encode(self, value: float, param_type: int) -> float:
        """A parameter value as PARAM_SET carries it."""
        ...

    def decode(self, value: float, param_type: int) -> float:
        """A PARAM_VALUE's value as the number it stands for."""
        ...


def adapter_for(autopilot: int | None) -> Autopilot:
    """The adapter of a heartbeat's MAV_AUTOPILOT (ArduPilot for any other)."""
    from server.autopilots import ardupilot, px4

    if autopilot == mavlink2.MAV_AUTOPILOT_PX4:
        return px4.ADAPTER
    return ardupilot.ADAPTER
