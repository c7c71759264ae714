"""``schedule`` times routes with precedence waits, checked by hand."""

from __future__ import annotations

import pytest

from missions.metrics import score
from missions.model import Mission
from missions.plan import schedule


def test_precedence_wait_hand_computed(chain: Mission) -> None:
    # v1 (1 m/s): origin -> A (10 m): arrive 10, recon 6 s -> ends 16;
    #             A -> B (10 m): arrive 26, ends 32.
    # v2 (2 m/s): origin -> A: arrive 5, waits for recon until 16, ends 17;
    #             A -> B: arrive 22, waits for B's recon until 32, ends 33.
    plan = schedule(chain, {1: ["A/0", "B/0"], 2: ["A/1", "B/1"]}, "hand")
    v1, v2 = plan.route(1).tasks, plan.route(2).tasks
    assert [x for t in v1 for x in (t.arrive_s, t.start_s, t.end_s)] == pytest.approx(
        [10, 10, 16, 26, 26, 32])
    assert [x for t in v2 for x in (t.arrive_s, t.start_s, t.end_s)] == pytest.approx(
        [5, 16, 17, 22, 32, 33])
    metrics = score(chain, plan)
    assert metrics["makespan_s"] == pytest.approx(33)
    assert metrics["total_time_s"] == pytest.approx(32 + 33)
    assert metrics["total_distance_m"] == pytest.approx(40)
    assert metrics["completion_rate"] == 1.0
    assert metrics["constraints_ok"] is True
    # matching: recon min(1, 1/0.5) = 1, strike min(1, 0.5/1) = 0.5
    assert metrics["matching_degree"] == pytest.approx(0.75)


def test_precedence_cycle_is_unscheduled(chain: Mission) -> None:
    # B/1 waits for B/0, behind A/1 on v2, which waits for A/0, behind B/1 on v1.
    # (Types do not matter to the schedule; the checker flags them separately.)
    plan = schedule(chain, {1: ["B/1", "A/0"], 2: ["A/1", "B/0"]}, "hand")
    assert sorted(plan.unscheduled) == ["A/0", "A/1", "B/0", "B/1"]
    assert plan.route(1).tasks == [] and plan.route(2).tasks == []


def test_unassigned_tasks_listed(chain: Mission) -> None:
    plan = schedule(chain, {1: ["A/0"], 2: []}, "hand")
    assert plan.unassigned == ["A/1", "B/0", "B/1"]
    assert plan.assignment() == {1: ["A/0"], 2: []}


def test_unknown_task_is_rejected(chain: Mission) -> None:
    with pytest.raises(ValueError, match="unknown task ids"):
        schedule(chain, {1: ["Z/0"]}, "hand")
