"""``pso`` and ``pso_std``: particle swarm optimisation on random keys.

Particles are random-key vectors in [0, 1) decoded by
:mod:`missions.allocators.decoding`; fitness is the lexicographic (done tasks,
utility ``U``). Population 50, 100 iterations, inertia 0.729 (the paper does
not give one; Clerc's constriction value), velocity clamped to 0.2 per key.
``pso`` uses the paper's learning factors C1 = C2 = 0.45; ``pso_std`` the
usual 1.49445, which the paper's values are far below.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.decoding import decode
from missions.allocators.ga import fitness
from missions.evaluate import Problem
from missions.model import Mission

POPULATION, ITERATIONS, INERTIA, VMAX = 50, 100, 0.729, 0.2
PAPER_C, STANDARD_C = 0.45, 1.49445


@dataclass
class Particle:
    """Position, velocity and personal best of one particle."""

    x: list[float]
    v: list[float]
    best_x: list[float]
    best: tuple[int, float]


def swarm(problem: Problem, rng: random.Random, count: int,
          deadline: Deadline | None = None) -> list[Particle]:
    """``count`` particles at random positions, zero velocity.

    Fewer (at least one) when the wall-clock ``deadline`` runs out first:
    scoring a particle of a 600-task mission takes tens of milliseconds.
    """
    out: list[Particle] = []
    for _ in range(count):
        if out and deadline is not None and deadline.timed_out():
            break
        x = [rng.random() for _ in range(2 * problem.n)]
        out.append(Particle(x, [0.0] * len(x), list(x), fitness(problem, x)))
    return out


def move(rng: random.Random, particle: Particle, leader: list[float], c: float) -> None:
    """One velocity and position update towards the personal best and ``leader``."""
    for k, xk in enumerate(particle.x):
        v = (INERTIA * particle.v[k] + c * rng.random() * (particle.best_x[k] - xk)
             + c * rng.random() * (leader[k] - xk))
        v = max(-VMAX, min(VMAX, v))
        particle.v[k] = v
        particle.x[k] = min(max(xk + v, 0.0), 1.0 - 1e-9)


def _run(mission: Mission, seed: int, time_limit_s: float | None, c: float,
         iterations: int | None = None) -> Allocation:
    deadline = Deadline(time_limit_s, iterations=iterations)  # compiling counts against it
    rng, problem = random.Random(seed), Problem(mission)
    particles = swarm(problem, rng, POPULATION, deadline)
    leader = max(particles, key=lambda p: p.best)
    best, best_x = leader.best, list(leader.best_x)
    iteration = 0
    while iteration < ITERATIONS and not deadline.expired():
        for particle in particles:
            if deadline.timed_out():
                break
            move(rng, particle, best_x, c)
            value = fitness(problem, particle.x)
            if value > particle.best:
                particle.best, particle.best_x = value, list(particle.x)
                if value > best:
                    best, best_x = value, list(particle.x)
        iteration += 1
    return Allocation(problem.to_assignment(decode(problem, best_x)), {"iterations": iteration})


@register("pso")
def pso_paper(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
              iterations: int | None = None) -> Allocation:
    """PSO with the paper's learning factors C1 = C2 = 0.45."""
    return _run(mission, seed, time_limit_s, PAPER_C, iterations)


@register("pso_std")
def pso_standard(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
    iterations: int | None = None,
) -> Allocation:
    """PSO with the standard learning factors C1 = C2 = 1.49445."""
    return _run(mission, seed, time_limit_s, STANDARD_C, iterations)
