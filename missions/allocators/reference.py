"""``reference``: the exact yardstick, :mod:`missions.allocators.exact` with an optional hint.

A hint gives CP-SAT a complete, feasible start; the model itself is in
:mod:`missions.allocators.exact`, which imports no heuristic. ``hint`` picks it:

* ``"auto"`` (the default): the game's best equilibrium, and on instances
  above :data:`SMALL_TASKS` tasks a short :mod:`missions.allocators.lns`
  search (the best plan for a user who wants the reference's answer);
* ``"none"``: no hint, so the yardstick owes nothing to any heuristic;
* any other registered method's name: that method's plan, within
  :data:`HINT_SHARE` of the budget (a benchmark hints only from a method it
  does not score).

``Plan.info["hint"]`` names what gave the hint. ``Plan.info`` also reports
each phase's status, the proven maximum of done tasks and the bound on ``U``
(``utility_bound``). With an iteration budget CP-SAT runs on one worker for
``iterations * WORK_PER_ITERATION`` units of its deterministic time, and the
hint's search for a fifth of ``iterations`` of its own, so the same seed gives
the same plan on any machine.
"""

from __future__ import annotations

import random

from missions.allocators import ITERATIVE, Allocation, allocate, allocator_names, register
from missions.allocators.budget import Deadline
from missions.allocators.exact import solve
from missions.evaluate import Problem, Routes
from missions.model import Mission

SMALL_TASKS = 20
"""Above this many tasks the automatic hint comes from a short ``lns`` search."""
HINT_SHARE = 0.2
"""Share of the budget the hint may take."""
WORK_PER_ITERATION = 0.01
"""CP-SAT deterministic time [its units, about seconds] per iteration of the budget."""


def auto_hint(problem: Problem, seed: int, deadline: Deadline) -> tuple[Routes, str]:
    """A feasible starting plan: the game's best equilibrium, ``lns`` on larger instances."""
    from missions.allocators.game import equilibria
    from missions.allocators.lns import search

    rng = random.Random(seed)
    if problem.n <= SMALL_TASKS:
        return [list(r) for r in equilibria(problem, rng, deadline)[0][1]], "game"
    return search(problem, rng, deadline)[1], "lns"


def method_hint(problem: Problem, method: str, seed: int, deadline: Deadline) -> Routes:
    """The plan of registered ``method`` within ``deadline``, as routes."""
    budget: dict[str, float | int] = {}
    if deadline.iterations is not None and method in ITERATIVE:
        budget["iterations"] = deadline.iterations
    if deadline.iterations is None:
        budget["time_limit_s"] = max(1e-3, deadline.left())
    plan = allocate(problem.mission, method, seed=seed, **budget)  # type: ignore[arg-type]
    return problem.from_assignment(plan.assignment())


@register("reference")
def reference(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
    iterations: int | None = None, hint: str = "auto",
) -> Allocation:
    """CP-SAT, lexicographic: most done tasks, then the best utility (see module doc)."""
    if hint not in ("auto", "none") and hint not in allocator_names():
        raise ValueError(f"unknown reference hint {hint!r}: 'auto', 'none' or a method name")
    if hint == "reference":
        raise ValueError("the reference cannot hint itself")
    deadline = Deadline(time_limit_s, default_s=30.0, iterations=iterations)
    problem = Problem(mission)
    routes_hint: Routes | None = None
    if hint != "none":
        budget = deadline.share(HINT_SHARE)
        if hint == "auto":
            routes_hint, hint = auto_hint(problem, seed, budget)
        else:
            routes_hint = method_hint(problem, hint, seed, budget)
    work = None if iterations is None else iterations * WORK_PER_ITERATION
    routes, info = solve(mission, deadline, seed, hint=routes_hint, problem=problem, work=work)
    info["hint"] = hint
    candidate = problem.evaluate(routes)
    hinted = problem.evaluate(routes_hint) if routes_hint is not None else None
    if hinted is not None and (candidate is None or hinted.key > candidate.key):
        assert routes_hint is not None
        routes = routes_hint
    return Allocation(problem.to_assignment(routes), info)
