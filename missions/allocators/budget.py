"""Wall-clock budgets for the search-based allocators."""

from __future__ import annotations

import time

DEFAULT_LIMIT_S = 5.0
"""Budget [s] when the caller gives none."""


class Deadline:
    """A wall-clock deadline: ``Deadline(2.0).expired()`` after two seconds."""

    def __init__(self, time_limit_s: float | None, default_s: float = DEFAULT_LIMIT_S) -> None:
        self.limit_s = default_s if time_limit_s is None else max(0.0, time_limit_s)
        self.started = time.perf_counter()

    def elapsed(self) -> float:
        """Seconds since the start [s]."""
        return time.perf_counter() - self.started

    def left(self) -> float:
        """Seconds left, never negative [s]."""
        return max(0.0, self.limit_s - self.elapsed())

    def expired(self) -> bool:
        """Whether the budget is spent."""
        return self.elapsed() >= self.limit_s
