"""Parameters of a vehicle: read one (PARAM_REQUEST_READ), set one and check its echo (PARAM_SET).

Both wait a bounded time for the PARAM_VALUE and retry, as a ground station
does; values are encoded as the vehicle's autopilot does (PX4: integers bytewise);
an echo that differs from the value sent (the vehicle clipped or refused
it) is an error, not a success.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.autopilots import Autopilot, adapter_for
from server.mavlink.commands import CommandError
from server.mavlink.link import MavlinkLink
from server.mavlink.vehicles import VehicleRegistry


@dataclass(frozen=True)
class ParamValue:
    """One parameter as the vehicle reported it."""

    value: float
    param_type: int
    """MAV_PARAM_TYPE of the parameter (sent back with a PARAM_SET)."""


def _name(msg: mavlink2.MAVLink_message) -> str:
    raw = msg.param_id
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.rstrip("\x00")


class ParamClient:
    """Reads and sets vehicle parameters over a :class:`MavlinkLink`."""

    def __init__(
        self,
        link: MavlinkLink,
        registry: VehicleRegistry,
        timeout_s: float = 1.0,
        retries: int = 5,
        cap_s: float = 10.0,
    ) -> None:
        self.link = link
        self.registry = registry
        self.timeout_s = timeout_s
        self.retries = retries
        self.cap_s = cap_s

    async def _value(self, sysid: int, name: str) -> ParamValue | None:
        def matches(m: mavlink2.MAVLink_message) -> bool:
            return m.get_type() == "PARAM_VALUE" and _name(m) == name

        try:
            msg = await self.registry.expect(
                sysid, matches, self.timeout_s, self.timeout_s, self.cap_s
            )
        except TimeoutError:
            return None
        kind = int(msg.param_type)
        return ParamValue(self._adapter(sysid).decode(float(msg.param_value), kind), kind)

    def _adapter(self, sysid: int) -> Autopilot:
        state = self.registry.vehicles.get(sysid)
        return adapter_for(state.autopilot if state is not None else None)

    async def read(self, sysid: int, name: str) -> ParamValue:
        """``name`` of vehicle ``sysid``; :class:`CommandError` if it never answers."""
        for _ in range(self.retries):
            msg = self.link.mav.param_request_read_encode(sysid, 1, name.encode(), -1)
            self.link.send(sysid, msg)
            found = await self._value(sysid, name)
            if found is not None:
                return found
        raise CommandError(f"vehicle {sysid}: no PARAM_VALUE for {name} ({self.retries} tries)")

    async def set(self, sysid: int, name: str, value: float, param_type: int) -> ParamValue:
        """Set ``name`` and check the echo; :class:`CommandError` if refused or unanswered."""
        for _ in range(self.retries):
            sent = self._adapter(sysid).encode(value, param_type)  # PX4: integers bytewise
            msg = self.link.mav.param_set_encode(sysid, 1, name.encode(), sent, param_type)
            self.link.send(sysid, msg)
            echo = await self._value(sysid, name)
            if echo is None:
                continue
            if math.isclose(echo.value, value, rel_tol=1e-6, abs_tol=1e-6):
                return echo
            raise CommandError(
                f"vehicle {sysid}: {name} set to {value:g} but it reports {echo.value:g}"
            )
        raise CommandError(f"vehicle {sysid}: no echo setting {name} ({self.retries} tries)")
