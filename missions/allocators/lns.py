"""``lns``: large-neighbourhood search from the game's equilibria, then CP-SAT polish.

1. The three equilibria of :mod:`missions.allocators.game` seed the search;
   each is annealed for a quarter of the search budget (different starts
   escape different basins), then the best goes on, cooler, for the rest.
2. Moves, with simulated-annealing acceptance on ``U`` at equal done count:

   * routing moves, one exact evaluation each: 2-opt* (swap the tails of two
     vehicles with the same capabilities), or-opt (move one to three
     consecutive tasks to another slot of any vehicle that can do them) and
     2-opt (reverse a segment of a route);
   * swaps of same-capability tasks between vehicles;
   * ruin and recreate: remove a few tasks (random, spatially related, or
     whole targets) together with their chain successors, so precedence
     stays repairable; re-insert either level by level (best exact insertion
     first) or chain by chain, jointly (the best few slots of a chain's head,
     each completed greedily). Insertion repairs precedence, range and
     resources by construction: only feasible candidates are kept.

   The best is polished by best-response moves. The search takes 85% of the
   budget (30% up to 20 tasks; all of it where the exact model is too large
   to build in the rest). The equilibria take at most 30% of the search
   budget, and every phase gets a share of what is left, so the whole run
   ends within its limit at any scale.
3. The rest of the budget goes to the exact model of
   :mod:`missions.allocators.exact`, hinted with the best plan; its answer
   is kept only if it ranks higher (so the search result is never lost). On
   small instances this phase proves the optimum.
"""

from __future__ import annotations

import math
import random

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.exact import arc_count, solve
from missions.allocators.game import best_response, equilibria
from missions.allocators.insertion import best_insertion, candidates, fill, remove
from missions.evaluate import Evaluation, Problem, Routes
from missions.model import Mission

SMALL_TASKS = 20
"""Up to this many tasks the exact phase gets most of the budget (it proves the optimum)."""
T_START, T_END = 3e-2, 1e-5
"""Annealing temperatures [units of U]."""
BRANCH = 3
"""Head slots tried when a chain is re-inserted jointly."""
SEGMENT_SHARE = 0.5
"""Share of iterations that try one routing move (2-opt*, or-opt, 2-opt)."""
CHAIN_SHARE = 0.5
"""Share of ruins recreated chain by chain (the rest level by level)."""
START_SHARE = 0.25
"""Share of the search budget each of the three equilibria gets as a start."""
EQUILIBRIA_SHARE = 0.3
"""Most of the search budget the three equilibria may take (large instances need it)."""
BUILD_S_PER_ARC = 60e-6
"""Rough time to build one arc of the exact model [s] (measured: 25-50 us on a loaded
two-core machine); the exact phase is tried only where its model can be built in time."""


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


def chains(problem: Problem, routes: Routes) -> list[list[int]]:
    """The unassigned tasks as chain suffixes (first task's predecessor is in place)."""
    placed = {j for r in routes for j in r}
    out, taken = [], set()
    for s in problem.specs:
        j = s.index
        if j in placed or j in taken or (problem.pred[j] >= 0 and problem.pred[j] not in placed):
            continue
        chain = [j]
        while (nxt := problem.succ[chain[-1]]) >= 0 and nxt not in placed:
            chain.append(nxt)
        taken.update(chain)
        out.append(chain)
    return out


def insert_chain(problem: Problem, routes: Routes, chain: list[int], branch: int) -> None:
    """Insert a chain jointly: the ``branch`` best slots of its head, each completed greedily.

    The best completion wins (most tasks placed, then ``U``); whatever of the
    chain fits nowhere stays out.
    """
    heads = []
    for _, i, pos in candidates(problem, routes, chain[0])[:12]:
        routes[i].insert(pos, chain[0])
        e = problem.evaluate(routes)
        del routes[i][pos]
        if e is not None:
            heads.append((e.key, i, pos))
    heads.sort(reverse=True)
    best: tuple[tuple[int, float], list[tuple[int, int]]] | None = None
    for _, i, pos in heads[:branch]:
        routes[i].insert(pos, chain[0])
        done = [(i, chain[0])]
        e = None
        for j in chain[1:]:
            move = best_insertion(problem, routes, j)
            if move is None:
                break
            routes[move[1]].insert(move[2], j)
            done.append((move[1], j))
            e = move[3]
        if e is None:  # only the head went in, at a slot checked feasible above
            e = problem.evaluate(routes)
            assert e is not None
        key = e.key
        if best is None or key > best[0]:
            best = (key, [(v, routes[v].index(j)) for v, j in done])
        for v, j in reversed(done):
            routes[v].remove(j)
    if best is not None:
        for (v, pos), j in zip(best[1], chain, strict=False):
            routes[v].insert(pos, j)


def recreate_chains(problem: Problem, routes: Routes, rng: random.Random) -> Evaluation:
    """Re-insert unassigned tasks chain by chain (random order), jointly per chain."""
    while True:
        pending = chains(problem, routes)
        if not pending:
            break
        rng.shuffle(pending)
        before = sum(map(len, routes))
        for chain in pending:
            insert_chain(problem, routes, chain, BRANCH)
        if sum(map(len, routes)) == before:
            break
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


def segment_move(problem: Problem, routes: Routes, rng: random.Random) -> Evaluation | None:
    """One classic routing move, at random: 2-opt* (swap route tails between two
    vehicles of the same kinds), or-opt (move 1-3 consecutive tasks to another
    slot, same route or another that can do them) or 2-opt (reverse a segment)."""
    used = [i for i, r in enumerate(routes) if r]
    if not used:
        return None
    kind = rng.random()
    a = rng.choice(used)
    ra = routes[a]
    if kind < 0.35:
        peers = problem.peers[a]
        if not peers:
            return None
        b = rng.choice(peers)
        rb = routes[b]
        x, y = rng.randint(0, len(ra)), rng.randint(0, len(rb))
        if x == len(ra) and y == len(rb):
            return None
        routes[a], routes[b] = ra[:x] + rb[y:], rb[:y] + ra[x:]
    elif kind < 0.8:
        size = rng.randint(1, min(3, len(ra)))
        x = rng.randint(0, len(ra) - size)
        segment = ra[x:x + size]
        b = rng.choice(problem.compatible[segment[0]])
        del ra[x:x + size]
        y = rng.randint(0, len(routes[b]))
        if b == a and y == x:
            return None
        routes[b][y:y] = segment
    else:
        if len(ra) < 2:
            return None
        x = rng.randint(0, len(ra) - 2)
        y = rng.randint(x + 2, len(ra))
        ra[x:y] = ra[x:y][::-1]
    return problem.evaluate(routes)


def anneal(problem: Problem, start: Routes, rng: random.Random, deadline: Deadline,
           t_start: float = T_START) -> tuple[Evaluation, Routes]:
    """Ruin-and-recreate and routing moves with simulated-annealing acceptance."""
    routes = [list(r) for r in start]
    current = problem.evaluate(routes)
    assert current is not None
    best, best_routes = current, [list(r) for r in routes]
    while not deadline.expired():
        trial = [list(r) for r in routes]
        draw = rng.random()
        if draw < SEGMENT_SHARE:
            moved = segment_move(problem, trial, rng)
            if moved is None:
                continue
            e = moved
        elif draw < SEGMENT_SHARE + 0.15:
            swapped = swap(problem, trial, rng)
            if swapped is None:
                continue
            e = swapped
        else:
            ruin(problem, trial, rng)
            if rng.random() < CHAIN_SHARE:
                e = recreate_chains(problem, trial, rng)
            else:
                e = recreate(problem, trial, rng)
        progress = deadline.progress()
        temperature = t_start * (T_END / t_start) ** progress
        if e.key > current.key or (e.n_done == current.n_done and rng.random() < math.exp(
                (e.utility - current.utility) / temperature)):
            current, routes = e, trial
            if e.key > best.key:
                best, best_routes = e, [list(r) for r in trial]
    return best, best_routes


def search(problem: Problem, rng: random.Random, deadline: Deadline,
           starts: list[Routes] | None = None) -> tuple[Evaluation, Routes]:
    """Anneal from each start (default: the game's equilibria), then go on from the best.

    Each start gets ``START_SHARE`` of the budget (different starts escape
    different basins); the rest continues from the best plan, cooler.
    """
    if starts is None:
        found = deadline.share(EQUILIBRIA_SHARE)
        starts = [routes for _, routes in equilibria(problem, rng, found)]
        deadline.consume(found)
    results = []
    per_start = deadline.share(START_SHARE)
    for routes in starts:
        start = per_start.fresh()
        results.append(anneal(problem, routes, rng, start))
        deadline.consume(start)
    best, best_routes = max(results, key=lambda er: er[0].key)
    if not deadline.expired():
        rest = deadline.share(0.95)
        best, best_routes = anneal(problem, best_routes, rng, rest, T_START / 10)
        deadline.consume(rest)
    polished = best_response(problem, best_routes, rng, deadline.share(1.0))
    return polished, best_routes


@register("lns")
def lns(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
        iterations: int | None = None) -> Allocation:
    """Game-seeded LNS, then a hinted exact polish (see the module docstring).

    Under an iteration budget (one per annealing move or best-response sweep)
    the whole budget goes to the search and the time-bound exact phase is
    skipped, so the plan depends on the seed only.
    """
    deadline = Deadline(time_limit_s, default_s=5.0, iterations=iterations)
    return improve(Problem(mission), None, seed, deadline)


def improve(problem: Problem, starts: list[Routes] | None, seed: int,
            total: Deadline) -> Allocation:
    """The search from ``starts`` (default: the game's equilibria), then the exact polish.

    ``total`` is the whole run's budget, already running (what came before counts).
    """
    mission = problem.mission
    rng = random.Random(seed)
    counted = total.iterations is not None
    share = 1.0 if counted else 0.3 if problem.n <= SMALL_TASKS else 0.85
    exact_fits = arc_count(problem) * BUILD_S_PER_ARC < (1 - share) * total.left() / 2
    if not exact_fits:
        share = 1.0
    search_budget = total.share(share)
    best, routes = search(problem, rng, search_budget, starts)
    total.consume(search_budget)
    info: dict[str, float | int | str | bool] = {"search_utility": best.utility}
    if counted:
        info["exact_status"] = "skipped (iteration budget)"
    elif not exact_fits:
        info["exact_status"] = "skipped (model too large for the budget)"
    elif total.left() > 0.05:
        exact, solver_info = solve(mission, total, seed, hint=routes, problem=problem)
        candidate = problem.evaluate(exact)
        info["exact_status"] = str(solver_info.get("status", "none"))
        info["proven"] = bool(solver_info.get("proven", False))
        if candidate is not None and candidate.key > best.key:
            best, routes = candidate, exact
    info["utility"] = best.utility
    return Allocation(problem.to_assignment(routes), info)
