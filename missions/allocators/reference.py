"""``reference``: the exact yardstick, :mod:`missions.allocators.exact` with a hint.

A hint (the game's best equilibrium; on instances above :data:`SMALL_TASKS`
tasks, a short :mod:`missions.allocators.lns` search) gives CP-SAT a complete,
feasible start; the model itself is in :mod:`missions.allocators.exact`,
which imports no heuristic. ``Plan.info["hint"]`` names the method that gave
the hint, so a benchmark can say what its yardstick was seeded with.
``Plan.info`` also reports each phase's status, the proven maximum of done
tasks and the bound on ``U`` (``utility_bound``).
"""

from __future__ import annotations

import random

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.exact import solve
from missions.evaluate import Problem, Routes
from missions.model import Mission

SMALL_TASKS = 20
"""Above this many tasks the reference hints from a short ``lns`` search."""
HINT_SHARE = 0.2
"""Share of the budget the ``lns`` hint may take on larger instances."""


def good_hint(problem: Problem, seed: int, deadline: Deadline) -> Routes:
    """A feasible starting plan: the game's best equilibrium, then ``lns`` on larger ones."""
    from missions.allocators.game import equilibria
    from missions.allocators.lns import search

    rng = random.Random(seed)
    if problem.n <= SMALL_TASKS:
        return [list(r) for r in equilibria(problem, rng, deadline)[0][1]]
    return search(problem, rng, Deadline(HINT_SHARE * deadline.limit_s))[1]


@register("reference")
def reference(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None
) -> Allocation:
    """CP-SAT, lexicographic: most done tasks, then the best utility (see module doc)."""
    deadline = Deadline(time_limit_s, default_s=30.0)
    problem = Problem(mission)
    hint = good_hint(problem, seed, deadline)
    routes, info = solve(mission, deadline, seed, hint=hint, problem=problem)
    info["hint"] = "game" if problem.n <= SMALL_TASKS else "lns"
    candidate, hinted = problem.evaluate(routes), problem.evaluate(hint)
    if candidate is None or (hinted is not None and hinted.key > candidate.key):
        routes = hint
    return Allocation(problem.to_assignment(routes), info)
