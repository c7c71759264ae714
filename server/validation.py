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
