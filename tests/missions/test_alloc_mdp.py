"""The allocation MDP: exact masks, telescoping reward, undone-task reasons."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from missions.allocators.mdp import N_FEATURES, REASONS, AllocationEnv
from missions.checker import check
from missions.evaluate import Problem
from missions.model import Mission, Target, Task, Vehicle
from missions.plan import schedule
from missions.scenarios import paper_scenario, sized_scenario


def _feasible_somewhere(problem: Problem, routes: list[list[int]], i: int, j: int) -> bool:
    for pos in range(len(routes[i]) + 1):
        routes[i].insert(pos, j)
        ok = problem.evaluate(routes) is not None
        del routes[i][pos]
        if ok:
            return True
    return False


@settings(max_examples=12, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([(3, 3), (5, 4), (6, 6)]), st.integers(0, 2**31))
def test_mask_admits_exactly_the_feasible_vehicles(seed: int, size: tuple[int, int],
                                                    walk: int) -> None:
    mission = sized_scenario(*size, seed)
    problem = Problem(mission)
    env, rng, total = AllocationEnv(problem), random.Random(walk), 0.0
    while not env.done:
        obs = env.observe()
        j = env.current
        for i in range(problem.n_vehicles):
            assert bool(obs.mask[i]) == _feasible_somewhere(problem, env.routes, i, j), (i, j)
        action = rng.choice([i for i in range(problem.n_vehicles) if obs.mask[i]])
        total += env.step(action)
        assert problem.evaluate(env.routes) is not None
    plan = schedule(mission, problem.to_assignment(env.routes), "walk")
    violations, done = check(mission, plan)
    assert all(v.constraint == "unassigned" for v in violations)
    assert len(done) == problem.n - len(env.undone)
    final = problem.evaluate(env.routes)
    assert final is not None
    caused = len(env.undone) - len(AllocationEnv(problem).undone)
    w = problem.weights
    expected = (final.n_done * (w.alpha + w.beta) / problem.n + final.utility
                - caused / problem.n)
    assert total == pytest.approx(expected, abs=1e-9)


def test_full_episode_reward_is_the_benchmark_score() -> None:
    problem = Problem(paper_scenario("small", 1))
    env = AllocationEnv(problem)
    total = 0.0
    while not env.done:
        obs = env.observe()
        assert obs.features.shape == (problem.n_vehicles, N_FEATURES)
        total += env.step(int(obs.mask.nonzero()[0][0]))
    final = problem.evaluate(env.routes)
    assert final is not None
    if final.n_done == problem.n:
        assert total == pytest.approx(problem.score(final), abs=1e-9)
    else:
        assert total < problem.score(final)


def test_masked_action_is_refused() -> None:
    problem = Problem(paper_scenario("small", 0))
    env = AllocationEnv(problem)
    blocked = [i for i, ok in enumerate(env.observe().mask) if not ok]
    with pytest.raises(ValueError, match="masked"):
        env.step(blocked[0])


def _mission(range_m: float, ammo: float) -> Mission:
    vehicles = [
        Vehicle(id=1, role="recon", capabilities={"recon": 1.0}, max_range_m=range_m,
                position=(0.0, 0.0, 10.0)),
        Vehicle(id=2, role="strike", capabilities={"strike": 1.0}, resources={"ammo": ammo},
                position=(0.0, 0.0, 10.0)),
    ]
    targets = [Target(id="far", position=(500.0, 0.0, 10.0), tasks=[
        Task(kind="recon"), Task(kind="strike", resource="ammo", resource_use=1.0)])]
    return Mission(vehicles=vehicles, targets=targets)


@pytest.mark.parametrize(("range_m", "ammo", "reasons"), [
    (100.0, 5.0, {"far/0": "out of range", "far/1": "precedence"}),
    (1000.0, 0.0, {"far/1": "no resources"}),
])
def test_undone_tasks_carry_their_reason(range_m: float, ammo: float,
                                         reasons: dict[str, str]) -> None:
    problem = Problem(_mission(range_m, ammo))
    env = AllocationEnv(problem)
    while not env.done:
        env.step(int(env.observe().mask.nonzero()[0][0]))
    assert {problem.specs[j].id: why for j, why in env.undone.items()} == reasons
    assert set(reasons.values()) <= set(REASONS)
