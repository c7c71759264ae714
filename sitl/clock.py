"""The simulator's clock: sim time, pacing against the wall clock, speed-up."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

logger = logging.getLogger(__name__)


class SimClock:
    """Owns simulated time and keeps it at `speedup` times the wall clock.

    Sim time advances in whole steps of `dt`, so it never drifts. The caller
    asks `wait_s` how long to wait before the next step and may spend that
    time servicing sockets. When the simulation falls more than `max_lag_s`
    of wall time behind, the clock logs one warning, forgets the debt and
    from then on runs as fast as it can from wherever it is.

    Args:
        dt: Sim time per step [s].
        speedup: Sim seconds per wall second; 0 or inf: as fast as possible.
        wall: Monotonic wall clock [s] (injectable for tests).
        max_lag_s: Wall-time debt that counts as "cannot keep up" [s].
    """

    def __init__(
        self,
        dt: float,
        speedup: float = 1.0,
        wall: Callable[[], float] = time.monotonic,
        max_lag_s: float = 0.25,
    ) -> None:
        if dt <= 0.0:
            raise ValueError(f"clock step must be positive, got {dt}")
        if speedup < 0.0 or math.isnan(speedup):
            raise ValueError(
                f"speed-up must be >= 0 (0 or inf: as fast as possible), got {speedup}"
            )
        self.dt = dt
        self.speedup = speedup
        self._free = speedup == 0.0 or math.isinf(speedup)
        self._wall = wall
        self._max_lag = max_lag_s
        self._steps = 0
        self._warned = False
        self._anchor_wall = wall()
        self._anchor_sim = 0.0
        self._window_wall = self._anchor_wall
        self._window_sim = 0.0

    @property
    def as_fast_as_possible(self) -> bool:
        """True when no pacing is requested."""
        return self._free

    @property
    def time_s(self) -> float:
        """Sim time since the clock started [s]."""
        return self._steps * self.dt

    @property
    def time_boot_ms(self) -> int:
        """Sim time since start [ms], as MAVLink's ``time_boot_ms``."""
        return int(self._steps * self.dt * 1000.0) & 0xFFFFFFFF

    @property
    def steps(self) -> int:
        """Steps taken since the clock started."""
        return self._steps

    def advance(self, steps: int = 1) -> None:
        """Move sim time forward by `steps` steps."""
        self._steps += steps

    def wait_s(self) -> float:
        """Wall seconds to wait before the next step to stay paced (0: go now)."""
        if self._free:
            return 0.0
        due = self._anchor_wall + (self.time_s - self._anchor_sim) / self.speedup
        now = self._wall()
        ahead = due - now
        if ahead < -self._max_lag:
            if not self._warned:
                logger.warning(
                    "simulation cannot keep up with speed-up %.3g; running as fast as it can",
                    self.speedup,
                )
                self._warned = True
            self._anchor_wall, self._anchor_sim = now, self.time_s
            return 0.0
        return max(ahead, 0.0)

    def achieved_speedup(self) -> float:
        """Sim seconds per wall second since the previous call (or since start)."""
        now, sim = self._wall(), self.time_s
        wall_elapsed = now - self._window_wall
        ratio = (sim - self._window_sim) / wall_elapsed if wall_elapsed > 0.0 else 0.0
        self._window_wall, self._window_sim = now, sim
        return ratio
