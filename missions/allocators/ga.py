"""``ga``: a random-key genetic algorithm with the paper's settings.

Population 50, 100 generations, mutation probability 0.8 (the paper's shared
settings), binary tournament selection, uniform crossover (probability 0.9)
and two elites. Individuals are random-key vectors decoded by
:mod:`missions.allocators.decoding`, an encoding that expresses every
precedence-feasible dispatch order; fitness is the lexicographic (done tasks,
utility ``U``) of :mod:`missions.metrics`. Stops early when the wall-time
budget is spent, checked before every fitness evaluation (a generation of a
600-task mission takes seconds), keeping the best individuals scored so far.
"""

from __future__ import annotations

import logging
import random

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.decoding import decode
from missions.evaluate import Problem
from missions.model import Mission

log = logging.getLogger(__name__)

POPULATION, GENERATIONS, MUTATION, CROSSOVER, ELITES = 50, 100, 0.8, 0.9, 2

Genome = list[float]


def fitness(problem: Problem, genome: Genome) -> tuple[int, float]:
    """(done tasks, utility) of the decoded genome."""
    evaluation = problem.evaluate(decode(problem, genome))
    assert evaluation is not None, "decoded candidates are feasible by construction"
    return evaluation.key


@register("ga")
def genetic(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
            iterations: int | None = None) -> Allocation:
    """Evolve random keys for 100 generations or until the budget (one per generation) is spent."""
    deadline = Deadline(time_limit_s, iterations=iterations)  # compiling counts against it
    rng, problem = random.Random(seed), Problem(mission)
    size = 2 * problem.n
    population = [[rng.random() for _ in range(size)] for _ in range(POPULATION)]
    scored = sorted(score_until(problem, population, deadline), reverse=True)
    generation = 0
    while generation < GENERATIONS and len(scored) > 1 and not deadline.expired():
        elites = scored[:ELITES]
        children: list[Genome] = []
        while len(children) < POPULATION - len(elites):
            a, b = _tournament(rng, scored), _tournament(rng, scored)
            child = _crossover(rng, a, b) if rng.random() < CROSSOVER else list(a)
            if rng.random() < MUTATION:
                _mutate(rng, child)
            children.append(child)
        born = score_until(problem, children, deadline)
        if len(born) < len(children):  # out of time mid-generation: keep the best of both
            scored = sorted(scored + born, reverse=True)[:POPULATION]
            break
        scored = sorted(elites + born, reverse=True)
        generation += 1
    best_key, best = scored[0]
    log.debug("ga: %d generations, best %s", generation, best_key)
    return Allocation(problem.to_assignment(decode(problem, best)),
                      {"generations": generation})


def score_until(problem: Problem, genomes: list[Genome],
                deadline: Deadline) -> list[tuple[tuple[int, float], Genome]]:
    """(fitness, genome) of each genome in turn until the wall-clock budget is spent.

    At least one is scored; an iteration budget is not counted here (a
    generation is one iteration), so it alone never cuts a population short.
    """
    out: list[tuple[tuple[int, float], Genome]] = []
    for g in genomes:
        if out and deadline.timed_out():
            break
        out.append((fitness(problem, g), g))
    return out


def _tournament(rng: random.Random, scored: list[tuple[tuple[int, float], Genome]]) -> Genome:
    a, b = rng.sample(range(len(scored)), 2)
    return scored[min(a, b)][1]


def _crossover(rng: random.Random, a: Genome, b: Genome) -> Genome:
    return [x if rng.random() < 0.5 else y for x, y in zip(a, b, strict=True)]


def _mutate(rng: random.Random, genome: Genome) -> None:
    for _ in range(max(1, len(genome) // 20)):
        genome[rng.randrange(len(genome))] = rng.random()
