"""The timing rule (travel, wait for the chain predecessor, service) agrees everywhere.

``plan.schedule`` and ``evaluate.Problem`` are proven equal in test_evaluate; here the
greedy allocators' ``fleet_state``, the exact model's integer schedule and the MDP of the
learned allocators are each checked against ``schedule`` on random plans.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from missions.allocators.decoding import decode
from missions.allocators.exact import TIME_SCALE, Model
from missions.allocators.fleet_state import initial_states
from missions.allocators.mdp import AllocationEnv
from missions.evaluate import Problem
from missions.plan import schedule
from missions.scenarios import sized_scenario

SIZES = st.sampled_from([(3, 3), (5, 5), (7, 4)])


def _ends(plan) -> dict[str, float]:
    return {t.task_id: t.end_s for r in plan.routes for t in r.tasks}


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), SIZES, st.integers(0, 2**31))
def test_fleet_state_times_equal_schedule(seed: int, size: tuple[int, int], walk: int) -> None:
    mission = sized_scenario(*size, seed)
    rng, states, ends = random.Random(walk), initial_states(mission), {}
    for spec in sorted(mission.task_specs(), key=lambda s: (s.order, s.index)):
        if spec.predecessor is not None and spec.predecessor not in ends:
            continue
        able = [s for s in states if s.can_take(spec)]
        if able:
            ready = ends[spec.predecessor] if spec.predecessor is not None else 0.0
            ends[spec.index] = rng.choice(able).take(mission, spec, ready)
    plan = schedule(mission, {s.vehicle.id: s.tasks for s in states}, "x")
    by_id = {s.id: s.index for s in mission.task_specs()}
    assert ends
    assert {by_id[t]: e for t, e in _ends(plan).items()} == pytest.approx(ends)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), SIZES, st.integers(0, 2**31))
def test_exact_models_integer_times_match_schedule(seed: int, size: tuple[int, int],
                                                   keys_seed: int) -> None:
    mission = sized_scenario(*size, seed)
    problem = Problem(mission)
    rng = random.Random(keys_seed)
    routes = decode(problem, [rng.random() for _ in range(2 * problem.n)])
    starts, _ = Model(problem)._integer_schedule(routes)
    plan = schedule(mission, problem.to_assignment(routes), "x")
    starts_s = {t.task_id: t.start_s for r in plan.routes for t in r.tasks}
    tolerance = (problem.n + 1) * 2 / TIME_SCALE  # each leg and service rounds down < 1 ms
    assert starts and set(starts) == {j for r in routes for j in r}
    for j, start_ms in starts.items():
        exact = starts_s[problem.specs[j].id]
        assert exact - tolerance <= start_ms / TIME_SCALE <= exact + 1e-9


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), SIZES, st.integers(0, 2**31))
def test_mdp_utility_matches_schedule(seed: int, size: tuple[int, int], walk: int) -> None:
    mission = sized_scenario(*size, seed)
    problem = Problem(mission)
    env, rng = AllocationEnv(problem), random.Random(walk)
    while not env.done:
        env.step(rng.choice([int(i) for i in env.observe().mask.nonzero()[0]]))
    plan = schedule(mission, problem.to_assignment(env.routes), "x")
    finish = sum(r.finish_s for r in plan.routes)
    assert env.current_eval.total_time_s == pytest.approx(finish)
    assert env.current_eval.distance_m == pytest.approx(sum(r.distance_m for r in plan.routes))
