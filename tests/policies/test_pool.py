"""Waypoint pool: generation, life cycle and counters, distance vs sequential assignment."""

from __future__ import annotations

import numpy as np
import pytest

from policies.pool import (
    LARGE_BOUND,
    SMALL_BOUND,
    PoolConfig,
    Status,
    WaypointPool,
    generate_pool,
)


@pytest.mark.parametrize("bounds,n,sep", [(SMALL_BOUND, 20, 1.0), (LARGE_BOUND, 100, 2.0)])
def test_pool_respects_bounds_and_separation(bounds, n: int, sep: float) -> None:
    pts = generate_pool(n, bounds, sep, np.random.default_rng(0))
    lo, hi = np.array(bounds[0]), np.array(bounds[1])
    assert pts.shape == (n, 3)
    assert np.all(pts >= lo) and np.all(pts <= hi)
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(n) * 1e9
    assert d.min() >= sep


def test_dense_pool_shrinks_separation_but_stays_spread() -> None:
    pts = generate_pool(500, SMALL_BOUND, 2.0, np.random.default_rng(1))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(500) * 1e9
    assert len(pts) == 500 and 0.1 < d.min() < 2.0


def test_pool_is_seeded() -> None:
    a = generate_pool(30, SMALL_BOUND, 1.0, np.random.default_rng(7))
    b = generate_pool(30, SMALL_BOUND, 1.0, np.random.default_rng(7))
    assert np.array_equal(a, b)


def _line_pool(mode: str) -> WaypointPool:
    # Vehicle 0 at x=0, vehicle 1 at x=10; waypoints at x = 9, 1 (in that order).
    wps = np.array([[9.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    return WaypointPool(wps, 2, PoolConfig(mode=mode, hold_steps=3, radius_m=0.5))


STARTS = np.array([[0.0, 0.0, 1.0], [10.0, 0.0, 1.0]])


def test_distance_mode_matches_globally() -> None:
    pool = _line_pool("distance")
    pool.assign(STARTS, 0.0)
    assert list(pool.target) == [1, 0]  # each takes the near one: 1 + 1 m in total


def test_sequential_mode_takes_waypoints_in_order() -> None:
    pool = _line_pool("sequential")
    pool.assign(STARTS, 0.0)
    assert list(pool.target) == [0, 1]  # vehicle 0 gets waypoint 0 however far it is


def test_life_cycle_and_counters_on_a_scripted_trajectory() -> None:
    pool = _line_pool("distance")
    pool.assign(STARTS, 0.0)
    assert list(pool.status) == [Status.CLAIMED, Status.CLAIMED]
    assert list(pool.owner) == [1, 0] and list(pool.assigned) == [1, 1]
    at = np.array([[1.0, 0.0, 1.2], [5.0, 0.0, 1.0]])
    for step in range(3):
        done, failed = pool.update(at, 0.1 * (step + 1))
        assert failed == []
    assert done == [0]
    assert pool.status[1] == Status.COMPLETED and pool.completed_by[1] == 0
    assert list(pool.completed) == [1, 0] and pool.target[0] == -1
    # Leaving the radius resets the hold count.
    pool.update(np.array([[1.0, 0.0, 1.0], [9.1, 0.0, 1.0]]), 0.4)
    pool.update(np.array([[1.0, 0.0, 1.0], [7.0, 0.0, 1.0]]), 0.5)
    for step in range(2):
        assert pool.update(np.array([[1.0, 0.0, 1.0], [9.0, 0.0, 1.0]]), 0.6 + step)[0] == []
    assert pool.update(np.array([[1.0, 0.0, 1.0], [9.0, 0.0, 1.0]]), 3.0)[0] == [1]
    assert pool.exhausted and pool.n_available == 0


def test_stagnant_claim_is_released_and_counted_as_failure() -> None:
    pool = WaypointPool(np.array([[5.0, 0.0, 1.0]]), 1,
                        PoolConfig(stagnation_s=2.0, claim_timeout_s=100.0))
    pool.assign(np.zeros((1, 3)), 0.0)
    still = np.zeros((1, 3))
    assert pool.update(still, 1.0) == ([], [])
    assert pool.update(still, 2.5) == ([], [0])
    assert pool.status[0] == Status.AVAILABLE and pool.owner[0] == -1
    assert list(pool.failed) == [1] and pool.target[0] == -1
    assert pool.assign(still, 2.6) == [0] and list(pool.assigned) == [2]


def test_claim_timeout_releases_even_with_progress() -> None:
    pool = WaypointPool(np.array([[50.0, 0.0, 1.0]]), 1,
                        PoolConfig(stagnation_s=100.0, claim_timeout_s=3.0))
    pool.assign(np.zeros((1, 3)), 0.0)
    for t in range(1, 5):
        _, failed = pool.update(np.array([[float(t), 0.0, 1.0]]), float(t))
    assert failed == [0] and list(pool.failed) == [1]


def test_mtsp_mode_uses_the_missions_allocator() -> None:
    wps = np.array([[1.0, 0.0, 1.0], [2.0, 0.0, 1.0], [-1.0, 0.0, 1.0], [-2.0, 0.0, 1.0]])
    starts = np.array([[0.5, 0.0, 1.0], [-0.5, 0.0, 1.0]])
    pool = WaypointPool(wps, 2, PoolConfig(mode="mtsp"), starts)
    pool.assign(starts, 0.0)
    assert list(pool.target) == [0, 2]


def test_unknown_mode_is_refused() -> None:
    with pytest.raises(ValueError, match="assignment mode"):
        WaypointPool(np.zeros((1, 3)), 1, PoolConfig(mode="nearest"))


def test_flat_bounds_keep_the_asked_spacing() -> None:
    flat = ((-20.0, -20.0, 5.0), (20.0, 20.0, 5.0))
    pts = generate_pool(12, flat, 3.0, np.random.default_rng(0))
    d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(12) * 1e9
    assert d.min() >= 3.0 and np.all(pts[:, 2] == 5.0)


def test_failed_claim_in_route_mode_is_tried_again() -> None:
    pool = WaypointPool(np.array([[5.0, 0.0, 1.0]]), 1, PoolConfig(stagnation_s=1.0),
                        routes=[[0]])
    pool.assign(np.zeros((1, 3)), 0.0)
    assert pool.update(np.zeros((1, 3)), 2.0) == ([], [0])
    assert not pool.exhausted
    assert pool.assign(np.zeros((1, 3)), 2.1) == [0] and pool.target[0] == 0
