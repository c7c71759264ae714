"""``mopso``: the hybrid-strategy multi-objective PSO (HS-MOPSO) baseline.

Objectives, all minimised: ``(undone tasks, -M, L, T)`` where the first is a
constraint measure (constraint-dominance, Deb's rule: fewer undone tasks wins
outright) and the rest are Pareto-compared. The hybrid initialisation draws
twice the population and keeps the best by *constrained particle selection*
(fewest undone tasks) and then *dominance-based selection* (non-dominated
first). A Pareto archive (at most 50, thinned by crowding distance) supplies
each particle's leader. Settings as the paper's: population 50, 100
iterations, C1 = C2 = 0.45. The archive is returned by :func:`pareto_archive`;
the allocator returns its compromise, the member with the best (done, U).
"""

from __future__ import annotations

import random

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.decoding import decode
from missions.allocators.pso import INERTIA, ITERATIONS, PAPER_C, POPULATION, move, swarm
from missions.evaluate import Evaluation, Problem
from missions.model import Mission

ARCHIVE = 50
Member = tuple[tuple[float, ...], list[float], Evaluation]


def objectives(problem: Problem, keys: list[float]) -> tuple[tuple[float, ...], Evaluation]:
    """(undone, -M, L, T) of the decoded keys, and their evaluation."""
    e = problem.evaluate(decode(problem, keys))
    assert e is not None
    return (float(problem.n - e.n_done), -e.matching, e.distance_m, e.total_time_s), e


def dominates(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Constraint-dominance: fewer undone tasks, else Pareto on the rest."""
    if a[0] != b[0]:
        return a[0] < b[0]
    return all(x <= y for x, y in zip(a[1:], b[1:], strict=True)) and a[1:] != b[1:]


def pareto_archive(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
    iterations: int | None = None,
) -> tuple[Problem, list[Member]]:
    """Run HS-MOPSO; the final archive as (objectives, keys, evaluation) triples."""
    deadline = Deadline(time_limit_s, iterations=iterations)  # compiling counts against it
    rng, problem = random.Random(seed), Problem(mission)
    pool = swarm(problem, rng, 2 * POPULATION, deadline)
    evaluated = [(objectives(problem, p.x), p) for p in pool]
    evaluated.sort(key=lambda s: (s[0][0][0], sum(dominates(o[0], s[0][0])
                                                  for o, _ in evaluated)))
    chosen = evaluated[:POPULATION]
    particles = [p for _, p in chosen]
    own = [scored[0] for scored, _ in chosen]  # each personal best's objectives, kept
    archive: list[Member] = []
    for scored, p in chosen:
        archive = _add(archive, scored, p.x)
    iteration = 0
    while iteration < ITERATIONS and not deadline.expired():
        for k, p in enumerate(particles):
            if deadline.timed_out():
                break
            move(rng, p, rng.choice(archive)[1], PAPER_C)
            objs, e = objectives(problem, p.x)
            if not dominates(own[k], objs):
                p.best_x, own[k] = list(p.x), objs
            archive = _add(archive, (objs, e), p.x)
        iteration += 1
    return problem, archive


@register("mopso")
def mopso(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
          iterations: int | None = None) -> Allocation:
    """HS-MOPSO; returns the archive's compromise plan (best done tasks, then ``U``)."""
    problem, archive = pareto_archive(mission, seed=seed, time_limit_s=time_limit_s,
                                      iterations=iterations)
    _, keys, _ = max(archive, key=lambda m: m[2].key)
    return Allocation(problem.to_assignment(decode(problem, keys)),
                      {"archive_size": len(archive), "inertia": INERTIA})


def _add(archive: list[Member], scored: tuple[tuple[float, ...], Evaluation],
         keys: list[float]) -> list[Member]:
    objs, e = scored
    if any(dominates(m[0], objs) or m[0] == objs for m in archive):
        return archive
    kept = [m for m in archive if not dominates(objs, m[0])] + [(objs, list(keys), e)]
    return kept if len(kept) <= ARCHIVE else _thin(kept)


def _thin(archive: list[Member]) -> list[Member]:
    crowding = [0.0] * len(archive)
    for axis in range(1, 4):
        order = sorted(range(len(archive)), key=lambda k: archive[k][0][axis])
        span = (archive[order[-1]][0][axis] - archive[order[0]][0][axis]) or 1.0
        crowding[order[0]] = crowding[order[-1]] = float("inf")
        for a, b, c in zip(order, order[1:], order[2:], strict=False):
            crowding[b] += (archive[c][0][axis] - archive[a][0][axis]) / span
    drop = min(range(len(archive)), key=lambda k: crowding[k])
    return archive[:drop] + archive[drop + 1:]
