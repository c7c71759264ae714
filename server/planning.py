"""Planning in a bounded pool of worker processes, never on the server's interpreter.

An allocator is CPU-bound Python: in a thread it would hold the interpreter
lock the control tick needs. Here each plan runs in a worker process forked
from a fork server that has imported the allocators once (a fresh interpreter,
not a copy of the server's threads), so workers start in milliseconds. Each
plan is capped at ``plan_time_limit_s`` (the allocators honour their budget; a
worker still running ``PLAN_GRACE_S`` past it is stopped), and at most
``workers + queue`` plans are in hand at once: the next request gets 429. At
shutdown the workers are stopped, whatever they are planning. Until the workers
have started (seconds after start-up on a loaded machine, while the fork server
imports the allocators) a plan runs in a thread instead, under the same cap, so
a server answers its first submission at once. The workers run ``nice`` steps
below the server (``plan_nice``): on a machine with fewer cores than busy
planners, the control tick and the HTTP API get the CPU first, and a plan,
being anytime, returns its best within its budget.
"""

from __future__ import annotations

import asyncio
import logging
import math
import multiprocessing
import os
import time
from concurrent.futures import CancelledError as FutureCancelled
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout

from pebble import ProcessExpired, ProcessPool

from missions.allocators import allocate
from missions.model import Mission
from missions.plan import Plan
from server.errors import SubmissionError

log = logging.getLogger(__name__)

WARM_HOLD_S = 0.5
"""How long each start-up task holds its worker [s]."""
PLAN_GRACE_S = 10.0
"""Beyond its time limit, how long a worker may take (start-up, imports, scoring) [s]."""


def _plan(mission: Mission, method: str, seed: int, time_limit_s: float) -> Plan:
    return allocate(mission, method, seed=seed, time_limit_s=time_limit_s)


def _warm(hold_s: float) -> None:
    """Start a worker with one small plan (a forked worker's first plan pays for lazy set-up,
    seconds on a loaded machine); held a moment so each warm-up lands on a worker of its own."""
    tiny = Mission.model_validate(
        {"vehicles": [{"id": 1, "position": [0.0, 0.0, 0.0]}], "waypoints": [[1.0, 1.0, 5.0]]}
    )
    for method in ("sequential", "hungarian"):
        allocate(tiny, method, seed=0, time_limit_s=1.0)
    time.sleep(hold_s)


def _lower_priority(increment: int) -> None:
    """Worker initializer: run ``increment`` nice steps below the server."""
    os.nice(increment)


def niceness() -> int:
    """The calling process's nice value (a worker's, when scheduled on the pool)."""
    return os.nice(0)


class PlanningPool:
    """A bounded process pool for allocators, with a cap on every plan's wall time."""

    def __init__(self, workers: int, queue: int, time_limit_s: float, nice: int = 0) -> None:
        self.workers, self.queue = workers, queue
        self.time_limit_s = time_limit_s
        self.in_hand = 0
        self._pool = ProcessPool(
            max_workers=workers,
            context=multiprocessing.get_context("spawn"),
            initializer=_lower_priority,
            initargs=(nice,),
        )
        self._warm = [self._pool.schedule(_warm, args=(WARM_HOLD_S,)) for _ in range(workers)]
        self._closed = False
        self._futures: set[Future[Plan]] = set()

    async def started(self, timeout_s: float) -> bool:
        """Wait (bounded) until the workers are ready; False if they are not by then."""
        if timeout_s <= 0:
            return self.ready
        try:
            await asyncio.wait_for(
                asyncio.gather(*(asyncio.wrap_future(f) for f in self._warm)), timeout_s
            )
        except Exception:  # a timeout, or a worker that failed to start
            return self.ready
        return True

    @property
    def ready(self) -> bool:
        """Whether the workers have started and imported the allocators (seconds at start)."""
        return all(f.done() for f in self._warm)

    def limit(self, asked_s: float | None) -> float:
        """The wall-time budget a plan gets: what was asked, at most ``time_limit_s`` [s]."""
        if asked_s is None or not math.isfinite(asked_s):
            return self.time_limit_s
        return min(asked_s, self.time_limit_s)

    async def plan(
        self, mission: Mission, method: str, seed: int, time_limit_s: float | None = None
    ) -> Plan:
        """Plan in a worker; 429 when the pool and its queue are full, 503 when stopping."""
        if self._closed:
            raise SubmissionError(503, "the server is shutting down")
        if self.in_hand >= self.workers + self.queue:
            raise SubmissionError(
                429,
                f"{self.in_hand} plans in hand (pool of {self.workers}, queue of "
                f"{self.queue}); try again shortly",
                headers={"Retry-After": str(math.ceil(self.time_limit_s))},
            )
        budget = self.limit(time_limit_s)
        log.info("planning with %s (budget %.1f s, %d in hand)", method, budget, self.in_hand)
        if not self.ready:
            return await self._plan_in_thread(mission, method, seed, budget)
        future: Future[Plan] = self._pool.schedule(
            _plan, args=(mission, method, seed, budget), timeout=budget + PLAN_GRACE_S
        )
        self.in_hand += 1
        self._futures.add(future)
        try:
            return await asyncio.wrap_future(future)
        except asyncio.CancelledError:
            if self._closed and future.cancelled():
                raise SubmissionError(503, "the server is shutting down") from None
            future.cancel()
            raise
        except FutureTimeout:
            raise SubmissionError(
                503, f"allocator {method!r} ran past its {budget:g} s budget and was stopped"
            ) from None
        except (ValueError, KeyError) as exc:  # the allocator's own word on the mission
            raise SubmissionError(422, f"cannot plan: {exc}", ["body"]) from None
        except (FutureCancelled, ProcessExpired) as exc:
            if self._closed:
                raise SubmissionError(503, "the server is shutting down") from None
            raise SubmissionError(503, f"the planning worker stopped ({exc})") from None
        finally:
            self.in_hand -= 1
            self._futures.discard(future)

    async def _plan_in_thread(
        self, mission: Mission, method: str, seed: int, budget: float
    ) -> Plan:
        """While the workers start (seconds after start-up): a thread, capped all the same."""
        self.in_hand += 1
        try:
            return await asyncio.to_thread(_plan, mission, method, seed, budget)
        except (ValueError, KeyError) as exc:
            raise SubmissionError(422, f"cannot plan: {exc}", ["body"]) from None
        finally:
            self.in_hand -= 1

    def close(self) -> None:
        """Stop every worker now (what they plan is dropped), and wait for them briefly."""
        if self._closed:
            return
        self._closed = True
        for future in list(self._futures):
            future.cancel()  # stops the worker that runs it
        self._pool.stop()
        self._pool.join(timeout=5)
