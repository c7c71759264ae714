"""A small ArduCopter-style parameter table (names, units and defaults as ArduCopter's)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from sitl.vehicle_models import VehicleModel

logger = logging.getLogger(__name__)

PARAM_TYPE_INT32 = 6
"""MAV_PARAM_TYPE_INT32."""
PARAM_TYPE_REAL32 = 9
"""MAV_PARAM_TYPE_REAL32."""


@dataclass
class Param:
    """One parameter: value, MAVLink type and accepted range."""

    name: str
    value: float
    param_type: int = PARAM_TYPE_REAL32
    low: float = -math.inf
    high: float = math.inf
    read_only: bool = False


class ParamTable:
    """Ordered parameters of one vehicle, looked up by name or index.

    Defaults follow ArduCopter's units (cm, cm/s, s); a few are derived
    from the airframe so a fresh vehicle flies its whole envelope.
    """

    def __init__(self, sysid: int, model: VehicleModel) -> None:
        cap = model.battery.capacity_mah
        speed_cms = round(model.limits.max_speed_xy_mps * 100.0)
        items = [
            Param("SYSID_THISMAV", sysid, PARAM_TYPE_INT32, 1, 255, read_only=True),
            Param("WPNAV_SPEED", speed_cms, low=20, high=speed_cms),
            Param("WPNAV_SPEED_UP", round(model.limits.max_climb_mps * 100), low=10, high=1000),
            Param("WPNAV_SPEED_DN", round(model.limits.max_descent_mps * 100), low=10, high=500),
            Param("RTL_ALT", 1500, PARAM_TYPE_INT32, 200, 300000),
            Param("LAND_SPEED", 100, PARAM_TYPE_INT32, 30, 200),
            Param("GUID_TIMEOUT", 3.0, low=0.1, high=5.0),
            Param("DISARM_DELAY", 0, PARAM_TYPE_INT32, 0, 127),
            Param("BATT_CAPACITY", cap, PARAM_TYPE_INT32, read_only=True),
            Param("BATT_LOW_MAH", round(0.15 * cap), PARAM_TYPE_INT32, 0, cap),
            Param("BATT_FS_LOW_ACT", 2, PARAM_TYPE_INT32, 0, 2),
        ]
        self._items = items
        self._by_name = {p.name: p for p in items}

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, name: str) -> float:
        return self._by_name[name].value

    def items(self) -> list[Param]:
        """Every parameter in index order."""
        return list(self._items)

    def lookup(self, name: str = "", index: int = -1) -> tuple[int, Param] | None:
        """A parameter by `index` if it is >= 0, else by `name`; None if unknown."""
        if index >= 0:
            return (index, self._items[index]) if index < len(self._items) else None
        param = self._by_name.get(name)
        return None if param is None else (self._items.index(param), param)

    def set(self, name: str, value: float) -> Param | None:
        """Set `name` to `value` (clipped to its range, integers rounded).

        Returns:
            The parameter after the change, or None if it is unknown. A
            read-only or non-finite value leaves the parameter unchanged.
        """
        param = self._by_name.get(name)
        if param is None:
            return None
        if param.read_only or not math.isfinite(value):
            logger.debug("parameter %s not changed (read-only or bad value %r)", name, value)
            return param
        value = min(max(value, param.low), param.high)
        param.value = float(round(value)) if param.param_type == PARAM_TYPE_INT32 else value
        return param
