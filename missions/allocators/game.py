"""``game``: the paper's potential game, solved by best-response dynamics.

Players are tasks; a player's strategy is the vehicle and position that serve
it. Every player's utility is the global potential ``Phi = U`` (ranked
lexicographically after the number of done tasks), so the game is an exact
potential game and its pure Nash equilibria are the local maxima of ``Phi``
under single-task moves. Starting from the three single-objective solutions
``S_M*`` (matching-max), ``S_L*`` (range-min) and ``S_T*`` (time-min), each
built by greedy insertion, players take turns moving to their exact best
response until nobody can improve. The best equilibrium is returned;
:func:`equilibria` gives all three (``lns`` starts from them).
"""

from __future__ import annotations

import logging
import random

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.insertion import best_insertion, construct, remove
from missions.evaluate import Evaluation, Problem, Routes
from missions.model import Mission

log = logging.getLogger(__name__)

PRIORS = ("match", "distance", "time")
BUILD_SHARE = 0.5
"""Share of a prior's budget for its construction (the rest: best responses)."""


def best_response(
    problem: Problem, routes: Routes, rng: random.Random, deadline: Deadline,
    top_k: int | None = None,
) -> Evaluation:
    """Move players to their best response until none improves ``(done, U)``."""
    current = problem.evaluate(routes)
    assert current is not None
    improved = True
    while improved and not deadline.expired():
        improved = False
        placed = {j for r in routes for j in r}
        order = list(range(problem.n))
        rng.shuffle(order)
        for j in order:
            if deadline.expired():
                break
            if j in placed:
                i, pos = remove(routes, j)
                move = best_insertion(problem, routes, j, "utility", top_k)
                if move is None or move[0] <= current.key:
                    routes[i].insert(pos, j)
                    continue
            elif problem.pred[j] < 0 or problem.pred[j] in placed:
                move = best_insertion(problem, routes, j, "utility", top_k)
                if move is None:
                    continue
                placed.add(j)
            else:
                continue
            _, i, pos, current = move
            routes[i].insert(pos, j)
            improved = True
    return current


def equilibria(
    problem: Problem, rng: random.Random, deadline: Deadline
) -> list[tuple[Evaluation, Routes]]:
    """The equilibria reached from ``S_M*``, ``S_L*`` and ``S_T*``, best first.

    Each prior gets an equal share of what is left of ``deadline`` (half of it
    for its construction), so on a large instance every prior is reached.
    """
    out = []
    for k, prior in enumerate(PRIORS):
        mine = deadline.share(1 / (len(PRIORS) - k))
        build = mine.share(BUILD_SHARE)
        routes = construct(problem, prior, build)
        mine.consume(build)
        out.append((best_response(problem, routes, rng, mine), routes))
        deadline.consume(mine)
    out.sort(key=lambda er: er[0].key, reverse=True)
    return out


@register("game")
def game(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
         iterations: int | None = None) -> Allocation:
    """Best equilibrium of the potential game from the three single-objective priors.

    An iteration is one best response of one player (or one insertion step of a
    construction).
    """
    deadline = Deadline(time_limit_s, iterations=iterations)  # compiling counts against it
    problem = Problem(mission)
    found = equilibria(problem, random.Random(seed), deadline)
    best, routes = found[0]
    log.debug("game equilibria: %s", [e.key for e, _ in found])
    return Allocation(problem.to_assignment(routes), {"equilibria": len(found)})
