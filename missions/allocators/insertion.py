"""Insertion moves shared by ``game``, ``lns`` and their constructions.

A task is inserted at every feasible position of every vehicle that can do it;
range and resources are checked incrementally, the candidates ranked by a
cheap estimate, and the best ``top_k`` timed exactly by
:meth:`missions.evaluate.Problem.evaluate` (precedence waits and cycles
included). Criteria: ``"utility"`` (the lexicographic (done, U) key),
``"distance"``, ``"time"`` (total time) and ``"match"`` (matching, then
distance): the paper's combined utility and its three single objectives.
"""

from __future__ import annotations

import random

from missions.allocators.budget import Deadline
from missions.evaluate import Evaluation, Problem, Routes

Move = tuple[tuple[float, ...], int, int, Evaluation]
"""(criterion value, higher is better; vehicle index; position; evaluation)."""


def criterion(name: str, e: Evaluation) -> tuple[float, ...]:
    """The value to maximise under criterion ``name``."""
    if name == "distance":
        return (e.n_done, -e.distance_m)
    if name == "time":
        return (e.n_done, -e.total_time_s)
    if name == "match":
        return (e.n_done, e.matching, -e.distance_m)
    return e.key


def candidates(problem: Problem, routes: Routes, j: int) -> list[tuple[float, int, int]]:
    """(estimated cost, vehicle, position) of every range- and resource-feasible slot."""
    p, out = problem, []
    name = p.resource[j]
    for i in p.compatible[j]:
        route = routes[i]
        if name is not None:
            used = sum(p.use[k] for k in route if p.resource[k] == name)
            if used + p.use[j] > p.capacity[i].get(name, 0.0) + 1e-9:
                continue
        length = p.route_length(i, route)
        nodes = [p.n + i, *route]
        for pos in range(len(route) + 1):
            before = nodes[pos]
            after = route[pos] if pos < len(route) else None
            delta = p.dist[before][j] + (p.dist[j][after] - p.dist[before][after]
                                         if after is not None else 0.0)
            if length + delta > p.max_range[i] + 1e-6:
                continue
            later = len(route) - pos + 1
            cost = (p.w_dist * delta + p.w_time * later * (delta / p.speed[i] + p.service[j])
                    - p.w_match * p.match[i][j])
            out.append((cost, i, pos))
    out.sort()
    return out


def best_insertion(
    problem: Problem, routes: Routes, j: int, name: str = "utility", top_k: int | None = 12
) -> Move | None:
    """The best exact insertion of task ``j`` into ``routes`` (``None``: nowhere fits)."""
    best: Move | None = None
    for _, i, pos in candidates(problem, routes, j)[:top_k]:
        routes[i].insert(pos, j)
        e = problem.evaluate(routes)
        del routes[i][pos]
        if e is not None:
            value = criterion(name, e)
            if best is None or value > best[0]:
                best = (value, i, pos, e)
    return best


def remove(routes: Routes, j: int) -> tuple[int, int]:
    """Take task ``j`` out of its route; returns where it was (vehicle, position)."""
    for i, route in enumerate(routes):
        if j in route:
            pos = route.index(j)
            del route[pos]
            return i, pos
    raise ValueError(f"task {j} is in no route")


def construct(problem: Problem, name: str, deadline: Deadline | None = None) -> Routes:
    """Greedy construction: chain level by level, the best insertion over all tasks first.

    When ``deadline`` expires part-way, the rest is appended cheaply (:func:`append_rest`),
    so a construction never outlives its budget by more than one task's best insertion.
    """
    routes: Routes = [[] for _ in range(problem.n_vehicles)]
    depth = max(s.order for s in problem.specs) + 1
    for level in range(depth):
        pending = [s.index for s in problem.specs if s.order == level]
        fill(problem, routes, pending, name, deadline=deadline)
    return routes


def append_rest(problem: Problem, routes: Routes, pending: list[int], name: str) -> None:
    """Append each pending task (in order) to the vehicle it costs least, by the estimate.

    Appending in chain-level order never creates a waiting cycle, so only range
    and resources are checked; no exact evaluation is needed.
    """
    placed = {j for r in routes for j in r}
    for j in pending:
        if problem.pred[j] >= 0 and problem.pred[j] not in placed:
            continue
        ends = [(c, i) for c, i, pos in candidates(problem, routes, j) if pos == len(routes[i])]
        if ends:
            cost, i = min(ends)
            routes[i].append(j)
            placed.add(j)


def fill(
    problem: Problem, routes: Routes, pending: list[int], name: str,
    rng: random.Random | None = None, deadline: Deadline | None = None,
) -> None:
    """Insert ``pending`` tasks greedily, dropping what fits nowhere.

    Without ``rng`` the best move over all pending tasks goes first; with it,
    tasks go in random order, each to its best slot (cheaper and more varied).
    Once ``deadline`` has expired (checked before every task's best insertion, without
    counting iterations) the rest is appended cheaply (:func:`append_rest`).
    """
    placed = {j for r in routes for j in r}
    pending = [j for j in pending if problem.pred[j] < 0 or problem.pred[j] in placed]
    if rng is not None:
        rng.shuffle(pending)
        for j in pending:
            move = best_insertion(problem, routes, j, name)
            if move is not None:
                routes[move[1]].insert(move[2], j)
        return
    while pending:
        if deadline is not None and deadline.expired():
            append_rest(problem, routes, pending, name)
            return
        moves = []
        for j in pending:
            if deadline is not None and deadline.timed_out():
                append_rest(problem, routes, pending, name)
                return
            if move := best_insertion(problem, routes, j, name):
                moves.append((move, j))
        if not moves:
            return
        (_, i, pos, _), j = max(moves, key=lambda mj: mj[0][0])
        routes[i].insert(pos, j)
        pending.remove(j)
