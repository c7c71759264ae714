"""Budgets for the search-based allocators: wall-clock time and, optionally, iterations.

A wall-clock budget makes a search's result depend on the machine's speed. An
iteration budget does not: every search checks :meth:`Deadline.expired` once
per iteration of its loops, and with ``iterations`` set the budget is spent
after that many checks, so the same seed gives the same plan on any machine.
Given alone, an iteration budget lifts the wall-clock default; given with a
time limit, whichever is spent first stops the search (then determinism holds
only while the iteration budget binds first).

Work inside one iteration that can take seconds on a large mission (a
construction, a population's scoring, a model's build, a network's rollout)
checks :meth:`Deadline.timed_out`, which counts nothing, so the time limit
holds at every scale without changing what an iteration budget counts.
OR-tools' routing search takes both limits through :func:`routing_limits`.
"""

from __future__ import annotations

import math
import time
from typing import Any

DEFAULT_LIMIT_S = 5.0
"""Budget [s] when the caller gives none."""


def check_limits(time_limit_s: float | None, iterations: int | None) -> None:
    """Refuse a budget that is not a positive finite time or a positive iteration count."""
    if time_limit_s is not None and not (math.isfinite(time_limit_s) and time_limit_s > 0):
        raise ValueError(f"time limit must be a positive finite number of seconds, "
                         f"got {time_limit_s!r}")
    if iterations is not None and (isinstance(iterations, bool) or not isinstance(
            iterations, int) or iterations < 1):
        raise ValueError(f"iteration budget must be a positive integer, got {iterations!r}")


class Deadline:
    """A budget: ``Deadline(2.0).expired()`` after two seconds (see the module docstring)."""

    def __init__(self, time_limit_s: float | None, default_s: float = DEFAULT_LIMIT_S,
                 iterations: int | None = None) -> None:
        if time_limit_s is None:
            self.limit_s = math.inf if iterations is not None else default_s
        else:
            self.limit_s = max(0.0, time_limit_s)
        self.iterations = iterations
        self.checks = 0
        self.started = time.perf_counter()

    def elapsed(self) -> float:
        """Seconds since the start [s]."""
        return time.perf_counter() - self.started

    def left(self) -> float:
        """Seconds left, never negative [s] (``inf`` under an iteration budget alone)."""
        return max(0.0, self.limit_s - self.elapsed())

    def timed_out(self) -> bool:
        """Whether the wall-clock budget is spent; counts no iteration.

        For checks inside one iteration (a construction, a population's
        scoring, a model's build), so a large instance stops on time while an
        iteration budget still counts what it counted before.
        """
        return self.elapsed() >= self.limit_s

    def iterations_left(self) -> int | None:
        """Checks left under the iteration budget (``None``: no iteration budget)."""
        return None if self.iterations is None else max(0, self.iterations - self.checks)

    def expired(self) -> bool:
        """Whether the budget is spent; counts one iteration."""
        if self.iterations is not None:
            if self.checks >= self.iterations:
                return True
            self.checks += 1
        return self.elapsed() >= self.limit_s

    def progress(self) -> float:
        """Share of the budget used, in [0, 1] (by iterations where they are the budget)."""
        if self.iterations is not None:
            by_count = self.checks / self.iterations
            if not math.isfinite(self.limit_s):
                return min(1.0, by_count)
            return min(1.0, max(by_count, self.elapsed() / max(self.limit_s, 1e-9)))
        return min(1.0, self.elapsed() / max(self.limit_s, 1e-9))

    def share(self, fraction: float) -> Deadline:
        """A sub-budget: ``fraction`` of the time and of the iterations left."""
        left = self.iterations_left()
        time_s = None if not math.isfinite(self.limit_s) else fraction * self.left()
        count = None if left is None else max(1, int(fraction * left))
        return self._new(time_s, count)

    def part(self, fraction: float) -> Deadline:
        """A fresh budget of ``fraction`` of this one's total time and iterations."""
        time_s = None if not math.isfinite(self.limit_s) else fraction * self.limit_s
        count = None if self.iterations is None else max(1, int(fraction * self.iterations))
        return self._new(time_s, count)

    def fresh(self) -> Deadline:
        """A budget of the same size as this one, starting now."""
        return self.part(1.0)

    def _new(self, time_s: float | None, count: int | None) -> Deadline:
        sub = Deadline(time_s, iterations=count)
        if time_s is None and count is None:
            sub.limit_s = math.inf
        return sub

    def consume(self, other: Deadline) -> None:
        """Count the iterations a sub-budget used against this one."""
        if self.iterations is not None:
            self.checks = min(self.iterations, self.checks + other.checks)


LNS_LIMIT_S = 3600
"""OR-tools' limit on each neighbourhood's completion search under an iteration budget [s]."""


def routing_limits(params: Any, deadline: Deadline) -> None:
    """Set OR-tools routing search parameters' own limits from ``deadline``.

    The time left, and under an iteration budget the number of solutions the
    search may find (one per iteration; OR-tools' local search is
    single-threaded and deterministic, so the same model gives the same
    routes on any machine). The iterations handed over are counted as used.
    """
    if math.isfinite(deadline.limit_s):
        params.time_limit.FromMilliseconds(max(10, int(1000 * deadline.left())))
    left = deadline.iterations_left()
    if left is not None:
        params.solution_limit = max(1, left)
        params.lns_time_limit.FromSeconds(LNS_LIMIT_S)  # its default 0.1 s is wall-clock
        deadline.checks = deadline.iterations or 0
