"""``sequential`` and ``hungarian`` on small hand-checked cases."""

from __future__ import annotations

import itertools
import random

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from missions.allocators import allocate, allocator_names
from missions.model import Mission, Vehicle, distance


def _pool(starts: list[tuple[float, float, float]], waypoints: list) -> Mission:
    vehicles = [Vehicle(id=i + 1, position=p) for i, p in enumerate(starts)]
    return Mission(vehicles=vehicles, waypoints=waypoints)


def test_builtin_allocators_are_registered() -> None:
    assert {"sequential", "hungarian"} <= set(allocator_names())


def test_unknown_method_is_refused() -> None:
    with pytest.raises(KeyError, match="unknown allocator"):
        allocate(_pool([(0, 0, 0)], [(1, 0, 0)]), "nope")


def test_vehicle_without_position_is_refused() -> None:
    mission = Mission(vehicles=[Vehicle(id=1)], waypoints=[(1, 0, 0)])
    with pytest.raises(ValueError, match="no start position"):
        allocate(mission, "hungarian")


def test_hungarian_two_by_two_obvious() -> None:
    # vehicle 1 sits next to wp2, vehicle 2 next to wp1: the crossing is optimal
    mission = _pool([(100, 0, 0), (0, 0, 0)], [(1, 0, 0), (99, 0, 0)])
    plan = allocate(mission, "hungarian")
    assert plan.assignment() == {1: ["wp2/0"], 2: ["wp1/0"]}
    assert plan.metrics["total_distance_m"] == pytest.approx(2.0)


def test_sequential_two_by_two_hands_out_in_turn() -> None:
    mission = _pool([(100, 0, 0), (0, 0, 0)], [(1, 0, 0), (99, 0, 0)])
    plan = allocate(mission, "sequential")
    assert plan.assignment() == {1: ["wp1/0"], 2: ["wp2/0"]}
    assert plan.metrics["total_distance_m"] == pytest.approx(198.0)


@pytest.mark.parametrize("seed", range(5))
def test_hungarian_first_round_equals_linear_sum_assignment(seed: int) -> None:
    rng = random.Random(seed)
    n = 4
    starts = [(rng.uniform(0, 100), rng.uniform(0, 100), 10.0) for _ in range(n)]
    points = [(rng.uniform(0, 100), rng.uniform(0, 100), 10.0) for _ in range(n)]
    plan = allocate(_pool(starts, points), "hungarian")
    cost = np.array([[distance(s, p) for p in points] for s in starts])
    rows, cols = linear_sum_assignment(cost)
    brute = min(sum(cost[i, perm[i]] for i in range(n))
                for perm in itertools.permutations(range(n)))
    assert plan.metrics["total_distance_m"] == pytest.approx(cost[rows, cols].sum())
    assert plan.metrics["total_distance_m"] == pytest.approx(brute)


def test_hungarian_respects_range_and_type(chain: Mission) -> None:
    plan = allocate(chain, "hungarian")
    assert plan.metrics["constraints_ok"] is True
    assert plan.metrics["completion_rate"] == 1.0
    assert set(plan.assignment()[1]) == {"A/0", "B/0"}


def test_sequential_leaves_out_what_nobody_can_take(chain: Mission, with_vehicle) -> None:
    mission = with_vehicle(chain, 1, resources={"ammo": 1})
    plan = allocate(mission, "sequential")
    assert plan.unassigned == ["B/1"]
    assert plan.metrics["constraints_ok"] is True
    assert plan.metrics["completion_rate"] == pytest.approx(0.75)
