"""A vehicle's parameter table: ArduCopter's names and defaults, saved per system id.

Values a ground station sets survive a restart: every change rewrites one
small text file per vehicle (``<data_dir>/sysid-<N>.parm``, MAVProxy's
``NAME VALUE`` format, non-default values only), read back when the vehicle
with that system id starts again.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.params_default import default_specs
from sitl.vehicle_models import VehicleModel

logger = logging.getLogger(__name__)

PARAM_TYPE_INT32 = mavlink2.MAV_PARAM_TYPE_INT32
PARAM_TYPE_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT_TYPES = frozenset({
    mavlink2.MAV_PARAM_TYPE_INT8, mavlink2.MAV_PARAM_TYPE_INT16, mavlink2.MAV_PARAM_TYPE_INT32,
    mavlink2.MAV_PARAM_TYPE_UINT8, mavlink2.MAV_PARAM_TYPE_UINT16, mavlink2.MAV_PARAM_TYPE_UINT32,
})  # fmt: skip
READ_ONLY = frozenset({"SYSID_THISMAV", "FORMAT_VERSION", "STAT_BOOTCNT"})
"""The fleet assigns system ids; the others are the firmware's own counters."""


@dataclass
class Param:
    """One parameter: value, MAVLink type and accepted range."""

    name: str
    value: float
    param_type: int = PARAM_TYPE_REAL32
    low: float = -math.inf
    high: float = math.inf
    read_only: bool = False
    default: float = 0.0


def param_file(data_dir: Path, sysid: int) -> Path:
    """Where vehicle `sysid` keeps its parameters."""
    return data_dir / f"sysid-{sysid}.parm"


class ParamTable:
    """Ordered parameters of one vehicle, looked up by name or index.

    Args:
        sysid: The vehicle's system id.
        model: Its airframe (speeds and battery defaults come from it).
        data_dir: Where set values are kept; None keeps them in memory only.
    """

    def __init__(self, sysid: int, model: VehicleModel, data_dir: Path | None = None) -> None:
        self._items = [
            Param(name, float(value), ptype, low, high, name in READ_ONLY, float(value))
            for name, value, ptype, low, high in default_specs(sysid, model)
        ]
        self._by_name = {p.name: p for p in self._items}
        self._index = {p.name: i for i, p in enumerate(self._items)}
        self.sysid = sysid
        self.path: Path | None = None
        if data_dir is not None:
            self.attach(data_dir)

    def attach(self, data_dir: Path) -> None:
        """Load this vehicle's saved values from `data_dir` and save changes there from now on."""
        self.path = param_file(data_dir, self.sysid)
        self._load(self.path)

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
        return None if param is None else (self._index[name], param)

    def set(self, name: str, value: float, persist: bool = True) -> Param | None:
        """Set `name` to `value` (clipped to its range, integers rounded) and save it.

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
        new = float(round(value)) if param.param_type in INT_TYPES else value
        if new != param.value:
            param.value = new
            if persist and self.path is not None:
                self._save(self.path)
        return param

    def _load(self, path: Path) -> None:
        try:
            text = path.read_text()
        except FileNotFoundError:
            return
        except OSError as exc:
            logger.warning("cannot read parameters from %s: %s", path, exc)
            return
        for number, line in enumerate(text.splitlines(), start=1):
            fields = line.split("#", 1)[0].replace(",", " ").split()
            if not fields:
                continue
            try:
                name, value = fields[0], float(fields[1])
            except (IndexError, ValueError):
                logger.warning("%s:%d: expected NAME VALUE, got %r", path, number, line)
                continue
            if self.set(name, value, persist=False) is None:
                logger.warning("%s:%d: unknown parameter %s ignored", path, number, name)
        logger.info("parameters of %s loaded from %s", path.stem, path)

    def _save(self, path: Path) -> None:
        changed = [p for p in self._items if p.value != p.default and not p.read_only]
        lines = [f"{p.name} {p.value:.7g}" for p in changed]
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text("".join(f"{line}\n" for line in lines))
            os.replace(tmp, path)
        except OSError as exc:
            logger.warning("cannot save parameters to %s: %s", path, exc)
