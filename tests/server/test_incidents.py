"""Near-miss incidents: the separation monitor's record, and `swarmlink up`'s exit status."""

from __future__ import annotations

import pytest

from server.execution.separation import SeparationMonitor
from server.up import NEAR_MISS_EXIT, format_results, outcome


def test_one_incident_per_approach_with_its_closest_distance_and_phases() -> None:
    mon = SeparationMonitor(1.5)
    far = {1: (0.0, 0.0, 10.0), 2: (5.0, 0.0, 10.0), 3: (0.0, 9.0, 10.0)}
    assert mon.update(far, 1.0) == []
    fresh = mon.update({1: (0.0, 0.0, 10.0), 2: (1.2, 0.0, 10.0), 3: (0.0, 9.0, 10.0)}, 2.0,
                       {1: "flying", 2: "landing", 3: "flying"})
    assert [(i.vehicles, i.phases, i.time_s) for i in fresh] == [((1, 2), ("flying", "landing"),
                                                                   2.0)]
    assert mon.update({1: (0.0, 0.0, 10.0), 2: (0.8, 0.0, 10.0)}, 2.5) == []  # same approach
    mon.update(far, 3.0)
    again = mon.update({1: (0.0, 0.0, 10.0), 2: (1.0, 0.0, 10.0)}, 4.0)
    assert len(again) == 1
    summary = mon.summary()
    assert summary["near_misses"] == 2
    first = summary["incidents"][0]  # type: ignore[index]
    assert first["distance_m"] == pytest.approx(0.8) and first["position"] == [0.4, 0.0, 10.0]
    assert summary["min_separation_m"] == pytest.approx(0.8)


def test_vehicles_on_the_ground_are_not_counted() -> None:
    mon = SeparationMonitor(1.5)
    assert mon.update({1: (0.0, 0.0, 0.1), 2: (0.5, 0.0, 0.1)}) == []
    assert mon.summary()["near_misses"] == 0 and mon.summary()["min_separation_m"] is None


def _view(near: int, status: str = "completed") -> dict[str, object]:
    incidents = [{"time_s": 3.0, "vehicles": [1, 2], "distance_m": 1.1,
                  "phases": ["flying", "flying"], "position": [0, 0, 10]}] * near
    return {"id": 1, "name": "m", "method": "hungarian", "status": status,
            "results": {"vehicles": [], "near_misses": near, "near_miss_m": 1.5,
                        "incidents": incidents,
                        "safety_filter": {"on": True, "ticks": 10, "ticks_changed": 2,
                                          "setpoints_changed": 3, "ticks_inside_margin": 0}}}


def test_up_exits_4_on_near_misses_unless_allowed(capsys: pytest.CaptureFixture[str]) -> None:
    assert outcome(_view(0)) == 0
    assert outcome(_view(1)) == NEAR_MISS_EXIT == 4
    assert "1 near-miss incident" in capsys.readouterr().err
    assert outcome(_view(1), allow_near_misses=True) == 0
    assert outcome(_view(0, "failed")) == 1


def test_the_results_table_lists_each_incident_and_the_filter() -> None:
    text = format_results(_view(2))
    assert "safety filter: on, changed set-points on 2 of 10 ticks (3 set-points)" in text
    assert text.count("flying/flying") == 2


def test_a_vehicle_missing_from_a_sample_does_not_end_or_repeat_its_approach() -> None:
    mon = SeparationMonitor(1.5)
    close = {1: (0.0, 0.0, 10.0), 2: (1.0, 0.0, 10.0), 3: (9.0, 0.0, 10.0)}
    assert len(mon.update(close, 1.0)) == 1
    mon.update({1: (0.0, 0.0, 10.0), 3: (9.0, 0.0, 10.0)}, 1.1)  # vehicle 2 too old to judge
    assert mon.update(close, 1.2) == [] and mon.near_misses == 1
