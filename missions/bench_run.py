"""One benchmark run: a method on a mission, here or in a fresh process that measures memory.

Peak memory is the resident set's high-water mark (``getrusage``'s
``ru_maxrss``), which covers what OR-tools, CP-SAT and torch allocate outside
Python (tracemalloc sees only Python's own objects, and slows the searches it
watches). A process is shared by whatever ran in it, so each measured run gets
a fresh child forked from a clean server process (multiprocessing's
``forkserver``, the solvers preloaded there); the figure reported is the
child's peak minus its resident set just before planning (solvers imported,
mission parsed), the memory the method itself needed.
"""

from __future__ import annotations

import multiprocessing
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from missions.allocators import _BUILTIN, allocate
from missions.model import Mission

LEARNED = ("drl", "gmp_drl", "gmp_drl+lns")
"""Methods that import torch: imported before the baseline is taken (start-up, not planning)."""


def run_here(mission: Mission, method: str, seed: int, budget_s: float,
             options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run ``method`` in this process: metrics, info and the whole call's time [s]."""
    started = time.perf_counter()
    plan = allocate(mission, method, seed=seed, time_limit_s=budget_s, options=options)
    return {**plan.metrics, "info": plan.info, "call_s": time.perf_counter() - started}


def _rss_mb() -> float:
    """Resident set now [MB] (Linux ``/proc``; elsewhere the high-water mark so far)."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _measured(mission_json: str, method: str, seed: int, budget_s: float,
              options: dict[str, Any] | None) -> dict[str, Any]:
    if method in LEARNED:
        import missions.allocators.dqn  # noqa: F401  (torch)
    mission = Mission.model_validate_json(mission_json)
    before = _rss_mb()
    row = run_here(mission, method, seed, budget_s, options)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    row.update(memory_mb=max(0.0, peak - before), peak_rss_mb=peak)
    return row


class Isolated:
    """Runs each method in a fresh child process and measures its memory (a context manager)."""

    def __enter__(self) -> Isolated:
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([f"missions.allocators.{m}" for m in _BUILTIN])
        self.pool = ProcessPoolExecutor(max_workers=1, mp_context=context,
                                        max_tasks_per_child=1)
        return self

    def __exit__(self, *exc: object) -> None:
        self.pool.shutdown()

    def run(self, mission: Mission, method: str, seed: int, budget_s: float,
            options: dict[str, Any] | None = None) -> dict[str, Any]:
        """Like :func:`run_here`, plus ``memory_mb`` and ``peak_rss_mb`` [MB]."""
        job = self.pool.submit(_measured, mission.model_dump_json(), method, seed, budget_s,
                               options)
        return job.result()
