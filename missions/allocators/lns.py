"""``lns``: large-neighbourhood search from the game's equilibria, then CP-SAT polish.

1. The three equilibria of :mod:`missions.allocators.game` seed the search.
2. Ruin and recreate (and swaps of same-capability tasks between vehicles)
   for 85% of the budget (30% up to 20 tasks): remove a few tasks
   (random, spatially related, or whole targets) together with their chain
   successors, so precedence stays repairable; re-insert every unassigned task
   whose predecessor is in place, best exact insertion first (which repairs
   precedence, range and resources by construction: only feasible candidates
   are kept). Acceptance is simulated annealing on ``U`` at equal done count;
   the best is kept, and polished by best-response moves.
3. The rest of the budget goes to the exact model of
   :mod:`missions.allocators.reference`, hinted with the best plan; its answer
   is kept only if it ranks higher (so the search result is never lost). On
   small instances this phase proves the optimum.
"""

from __future__ import annotations

import math
import random

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.game import best_response, equilibria
from missions.allocators.insertion import fill, remove
from missions.allocators.reference import solve
from missions.evaluate import Evaluation, Problem, Routes
from missions.model import Mission

SMALL_TASKS = 20
"""Up to this many tasks the exact phase gets most of the budget (it proves the optimum)."""
T_START, T_END = 3e-2, 1e-5
"""Annealing temperatures [units of U]."""


def ruin(problem: Problem, routes: Routes, rng: random.Random) -> list[int]:
    """Remove some tasks and their successors; returns what was removed."""
    placed = [j for r in routes for j in r]
    if not placed:
        return []
    q = rng.randint(2, max(2, min(12, problem.n // 4)))
    kind = rng.random()
    seed = rng.choice(placed)
    if kind < 0.4:
        chosen = rng.sample(placed, min(q, len(placed)))
    elif kind < 0.8:
        chosen = sorted(placed, key=lambda j: problem.dist[seed][j])[:q]
    else:
        target = problem.specs[seed].target_id
        chosen = [j for j in placed if problem.specs[j].target_id == target]
    removed = set(chosen)
    for s in problem.specs:
        if problem.pred[s.index] in removed and s.index in placed:
            removed.add(s.index)
    for j in removed:
        remove(routes, j)
    return sorted(removed)


def recreate(problem: Problem, routes: Routes, rng: random.Random) -> Evaluation:
    """Re-insert unassigned tasks, chain level by level; returns the evaluation."""
    depth = max(s.order for s in problem.specs) + 1
    for level in range(depth):
        placed = {j for r in routes for j in r}
        pending = [s.index for s in problem.specs if s.order == level and s.index not in placed]
        fill(problem, routes, pending, "utility", rng if rng.random() < 0.7 else None)
    e = problem.evaluate(routes)
    assert e is not None
    return e


def swap(problem: Problem, routes: Routes, rng: random.Random) -> Evaluation | None:
    """Exchange two tasks needing the same capability on different vehicles."""
    placed = [(i, k) for i, r in enumerate(routes) for k in range(len(r))]
    if len(placed) < 2:
        return None
    (a, x), (b, y) = rng.sample(placed, 2)
    ja, jb = routes[a][x], routes[b][y]
    if a == b or problem.specs[ja].task.needs != problem.specs[jb].task.needs:
        return None
    routes[a][x], routes[b][y] = jb, ja
    return problem.evaluate(routes)


def search(problem: Problem, rng: random.Random, deadline: Deadline) -> tuple[Evaluation, Routes]:
    """Ruin-and-recreate with annealing from the best equilibrium."""
    seeds = equilibria(problem, rng, deadline)
    best, best_routes = seeds[0][0], [list(r) for r in seeds[0][1]]
    current, routes = best, [list(r) for r in best_routes]
    while not deadline.expired():
        trial = [list(r) for r in routes]
        if rng.random() < 0.3:
            swapped = swap(problem, trial, rng)
            if swapped is None:
                continue
            e = swapped
        else:
            ruin(problem, trial, rng)
            e = recreate(problem, trial, rng)
        progress = min(1.0, deadline.elapsed() / max(deadline.limit_s, 1e-9))
        temperature = T_START * (T_END / T_START) ** progress
        if e.key > current.key or (e.n_done == current.n_done and rng.random() < math.exp(
                (e.utility - current.utility) / temperature)):
            current, routes = e, trial
            if e.key > best.key:
                best, best_routes = e, [list(r) for r in trial]
    polished = best_response(problem, best_routes, rng, Deadline(0.05 * deadline.limit_s))
    return polished, best_routes


@register("lns")
def lns(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None) -> Allocation:
    """Game-seeded LNS, then a hinted exact polish (see the module docstring)."""
    total = Deadline(time_limit_s, default_s=5.0)
    problem, rng = Problem(mission), random.Random(seed)
    share = 0.3 if problem.n <= SMALL_TASKS else 0.85
    best, routes = search(problem, rng, Deadline(share * total.limit_s))
    info: dict[str, float | int | str | bool] = {"search_utility": best.utility}
    if total.left() > 0.05:
        exact, solver_info = solve(mission, total, seed, hint=routes)
        candidate = problem.evaluate(exact)
        info["exact_status"] = str(solver_info.get("status", "none"))
        info["proven"] = bool(solver_info.get("proven", False))
        if candidate is not None and candidate.key > best.key:
            best, routes = candidate, exact
    info["utility"] = best.utility
    return Allocation(problem.to_assignment(routes), info)
