"""The fast evaluator agrees with schedule + checker + metrics on random candidates."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from missions.evaluate import Problem
from missions.metrics import score
from missions.plan import schedule
from missions.scenarios import paper_scenario

SMALL = paper_scenario("small", 0)
PROBLEM = Problem(SMALL)


def _random_routes(rng: random.Random, keep: float) -> list[list[int]]:
    """Random chain prefixes on random compatible vehicles, mostly in chain order."""
    routes: list[list[int]] = [[] for _ in range(PROBLEM.n_vehicles)]
    order = list(range(PROBLEM.n))
    rng.shuffle(order)
    if rng.random() < 0.7:
        order.sort(key=lambda j: PROBLEM.specs[j].order)
    for j in order:
        p = PROBLEM.pred[j]
        if rng.random() < keep and PROBLEM.compatible[j] and (p < 0 or rng.random() < 0.95):
            routes[rng.choice(PROBLEM.compatible[j])].append(j)
    return routes


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.2, 1.0))
def test_evaluator_matches_metrics(seed: int, keep: float) -> None:
    routes = _random_routes(random.Random(seed), keep)
    evaluation = PROBLEM.evaluate(routes)
    plan = schedule(SMALL, PROBLEM.to_assignment(routes), "x")
    metrics = score(SMALL, plan)
    feasible = metrics["constraints_ok"] and metrics["tasks_done"] == sum(map(len, routes))
    assert (evaluation is not None) == feasible
    if evaluation is not None:
        assert evaluation.n_done == metrics["tasks_done"]
        assert evaluation.utility == pytest.approx(metrics["utility"])
        assert evaluation.total_time_s == pytest.approx(metrics["total_time_s"])
        assert evaluation.makespan_s == pytest.approx(metrics["makespan_s"])
        assert evaluation.distance_m == pytest.approx(metrics["total_distance_m"])


def test_assignment_round_trip() -> None:
    routes = _random_routes(random.Random(1), 1.0)
    assert PROBLEM.from_assignment(PROBLEM.to_assignment(routes)) == routes
