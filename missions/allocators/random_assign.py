"""``random``: the paper's RANDOM baseline, constraint-blind on purpose.

Each task goes to a uniformly drawn vehicle of a matching type, in a random
chain-respecting order; range and resources are not checked, so the plan may
break them and the checker reports it. A task no vehicle can do stays
unassigned.
"""

from __future__ import annotations

import random

from missions.allocators import register
from missions.allocators.decoding import chain_order
from missions.evaluate import Problem
from missions.model import Mission
from missions.plan import Assignment


@register("random")
def random_assign(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None
) -> Assignment:
    """A random type-matched assignment (``time_limit_s`` is unused)."""
    rng = random.Random(seed)
    problem = Problem(mission)
    routes: list[list[int]] = [[] for _ in range(problem.n_vehicles)]
    for j in chain_order(problem, [rng.random() for _ in range(problem.n)]):
        matching = [i for i in range(problem.n_vehicles) if problem.match[i][j] > 0]
        if matching:
            routes[rng.choice(matching)].append(j)
    return problem.to_assignment(routes)
