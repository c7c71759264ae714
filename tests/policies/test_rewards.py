"""Each reward term on a constructed state."""

from __future__ import annotations

import numpy as np
import pytest

from policies.rewards import RewardConfig, RewardInputs, compute_rewards

OFF = {f: 0.0 for f in ("idle", "assigned", "distance_shaping", "progress", "toward", "away",
                        "inside", "outside", "no_target", "tilt", "low_altitude",
                        "spacing_bonus", "near_miss", "completion", "collision")}


def _inputs(**kw: object) -> RewardInputs:
    base: dict[str, object] = dict(
        speed=np.array([1.0]), has_target=np.array([True]), distance=np.array([5.0]),
        prev_distance=np.array([5.0]), v_parallel=np.array([0.0]), inside=np.array([False]),
        assigned=np.array([False]), completions=np.array([0]), tilted=np.array([False]),
        altitude=np.array([5.0]), neighbour_distance=np.array([[np.inf]]),
        collided=np.array([False]), near_miss_m=1.5)
    base.update(kw)
    return RewardInputs(**base)  # type: ignore[arg-type]


def _only(term: str, **kw: float) -> RewardConfig:
    values = {**OFF, "close_neighbour_units": 0.0}
    values.pop(term, None)
    values.update(kw)
    return RewardConfig(**values)  # type: ignore[arg-type]


@pytest.mark.parametrize("term,inputs,expected", [
    ("idle", dict(speed=np.array([0.01])), -0.3),
    ("assigned", dict(assigned=np.array([True])), 0.3),
    ("distance_shaping", dict(distance=np.array([2.5])), 0.8 * 0.75),
    ("progress", dict(prev_distance=np.array([5.3])), 0.4 * 0.3),
    ("progress", dict(prev_distance=np.array([9.0])), 0.4 * 0.5),
    ("progress", dict(prev_distance=np.array([np.nan])), 0.0),
    ("toward", dict(v_parallel=np.array([2.0])), 0.4),
    ("away", dict(v_parallel=np.array([-1.0])), -0.2),
    ("inside", dict(inside=np.array([True])), 2.5),
    ("outside", {}, -0.1),
    ("no_target", dict(has_target=np.array([False])), -0.2),
    ("tilt", dict(tilted=np.array([True])), -0.1),
    ("low_altitude", dict(altitude=np.array([0.3])), -0.5),
    ("completion", dict(completions=np.array([1])), 12.0),  # 20, clipped to 12
    ("collision", dict(collided=np.array([True])), -10.0),
])
def test_each_term(term: str, inputs: dict[str, object], expected: float) -> None:
    r = compute_rewards(_inputs(**inputs), _only(term))
    assert r[0] == pytest.approx(expected)


def test_completion_decays_with_count_to_a_floor() -> None:
    cfg = _only("completion", clip_high=100.0)
    got = [compute_rewards(_inputs(completions=np.array([k])), cfg)[0] for k in (1, 2, 5, 9)]
    assert got == pytest.approx([20.0, 16.0, 6.0, 6.0])


def test_neighbour_terms_in_separation_units() -> None:
    d = np.array([[np.inf, 0.6, 3.0], [0.6, np.inf, 10.0], [3.0, 10.0, np.inf]])
    n = 3
    base = dict(speed=np.ones(n), has_target=np.ones(n, bool), distance=np.full(n, 5.0),
                prev_distance=np.full(n, 5.0), v_parallel=np.zeros(n), inside=np.zeros(n, bool),
                assigned=np.zeros(n, bool), completions=np.zeros(n), tilted=np.zeros(n, bool),
                altitude=np.full(n, 5.0), neighbour_distance=d, collided=np.zeros(n, bool))
    close = compute_rewards(_inputs(**base, near_miss_m=1.5),
                            _only("close_neighbour_units", close_neighbour_units=1.0))
    assert close == pytest.approx([-0.4, -0.4, 0.0])
    spacing = compute_rewards(_inputs(**base, near_miss_m=1.5), _only("spacing_bonus"))
    assert spacing == pytest.approx([0.012, 0.0, 0.012])
    near = compute_rewards(_inputs(**base, near_miss_m=1.5), _only("near_miss"))
    assert near == pytest.approx([-1.0, -1.0, 0.0])
    # The nano's near-miss distance is 0.3 m: 0.6 m apart is 3 units, no longer close.
    nano = compute_rewards(_inputs(**base, near_miss_m=0.3),
                           _only("close_neighbour_units", close_neighbour_units=1.0))
    assert nano == pytest.approx([0.0, 0.0, 0.0])


def test_clip_applies_to_all_but_collision() -> None:
    r = compute_rewards(_inputs(speed=np.array([0.0]), altitude=np.array([0.1]),
                                has_target=np.array([False]), tilted=np.array([True]),
                                neighbour_distance=np.array([[np.inf]]),
                                collided=np.array([True])), RewardConfig(idle=-5.0))
    assert r[0] == pytest.approx(-3.0 - 10.0)
