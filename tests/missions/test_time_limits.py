"""Time limits hold at scale: a small limit on a 600-task mission, every time-bounded method.

The bound is generous (``limit * 1.5 + 2 s``, the whole ``allocate`` call,
scheduling and scoring included) so it holds on a loaded machine; a method
that runs its construction, model building or rollout to the end regardless
of its limit takes tens of seconds here and fails it.
"""

from __future__ import annotations

import importlib
import time

import pytest

from missions.allocators import allocate, allocator_names
from missions.allocators.budget import Deadline
from missions.checker import check, hard_violations
from missions.model import Mission
from missions.scenarios import paper_scenario

LIMIT_S = 1.0
TIMED = ["ga", "pso", "mopso", "game", "lns", "routing", "reference", "drl", "gmp_drl",
         "gmp_drl+lns"]
"""Every method that takes a time limit on missions with chains."""


@pytest.fixture(scope="module")
def huge() -> Mission:
    allocator_names()  # importing the solvers and torch is start-up, not planning
    importlib.import_module("missions.allocators.dqn")
    return paper_scenario("200x200", 0)


@pytest.mark.parametrize("method", TIMED)
def test_a_small_limit_holds_on_600_tasks(huge: Mission, method: str) -> None:
    started = time.perf_counter()
    plan = allocate(huge, method, seed=0, time_limit_s=LIMIT_S)
    wall = time.perf_counter() - started
    assert wall <= LIMIT_S * 1.5 + 2.0, f"{method} took {wall:.1f} s for a {LIMIT_S} s limit"
    violations, done = check(huge, plan)
    assert hard_violations(violations) == []
    assert len(done) > 0.5 * plan.metrics["tasks_total"], "the plan so far is returned"


def test_timed_out_counts_no_iteration() -> None:
    deadline = Deadline(None, iterations=2)
    assert not any(deadline.timed_out() for _ in range(10))
    assert deadline.checks == 0 and deadline.iterations_left() == 2
    assert Deadline(1e-9).timed_out()
