"""Checks on a submitted mission that the mission model leaves to the server."""

from __future__ import annotations

import math
from typing import Any

from missions.model import Mission
from server.errors import SubmissionError


def require_finite(mission: Mission) -> None:
    """422 naming the first NaN or infinite number in ``mission`` (JSON accepts both)."""
    found = _first_non_finite(mission.model_dump(mode="python"), ["body"])
    if found is not None:
        loc, value = found
        where = ".".join(str(p) for p in loc[1:])
        raise SubmissionError(422, f"{where} is {value}: numbers must be finite", loc)


def require_limits(mission: Mission, max_vehicles: int, max_tasks: int) -> None:
    """422 for a mission larger than the server takes (``max_vehicles``, ``max_tasks``)."""
    if len(mission.vehicles) > max_vehicles:
        raise SubmissionError(
            422,
            f"{len(mission.vehicles)} vehicles; a mission may name at most {max_vehicles}",
            ["body", "vehicles"],
        )
    tasks = sum(len(t.tasks) for t in mission.targets)
    if tasks > max_tasks:
        raise SubmissionError(
            422, f"{tasks} tasks; a mission may hold at most {max_tasks}", ["body", "targets"]
        )


def _first_non_finite(value: Any, loc: list[str | int]) -> tuple[list[str | int], float] | None:
    if isinstance(value, float) and not math.isfinite(value):
        return loc, value
    items: Any = ()
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list | tuple):
        items = enumerate(value)
    for key, item in items:
        found = _first_non_finite(item, [*loc, key])
        if found is not None:
            return found
    return None
