"""The checker rejects each kind of violation on hand-made plans."""

from __future__ import annotations

import pytest

from missions.checker import check, hard_violations
from missions.metrics import score
from missions.model import Mission
from missions.plan import Plan, PlannedTask, VehicleRoute, schedule

GOOD = {1: ["A/0", "B/0"], 2: ["A/1", "B/1"]}


def _kinds(mission: Mission, plan: Plan) -> set[str]:
    return {v.constraint for v in check(mission, plan)[0]}


def test_good_plan_passes(chain: Mission) -> None:
    violations, done = check(chain, schedule(chain, GOOD, "hand"))
    assert violations == []
    assert done == {"A/0", "A/1", "B/0", "B/1"}


def test_type_mismatch(chain: Mission) -> None:
    plan = schedule(chain, {1: ["A/0", "A/1", "B/0"], 2: ["B/1"]}, "hand")
    violations, done = check(chain, plan)
    # v1 carries no ammunition either, so the strike also overdraws a resource
    assert {(v.constraint, v.task_id) for v in violations} == {
        ("type_matching", "A/1"), ("resource", "A/1")}
    assert done == {"A/0"}


def test_max_range(chain: Mission, with_vehicle) -> None:
    mission = with_vehicle(chain, 0, max_range_m=15.0)
    violations, done = check(mission, schedule(mission, GOOD, "hand"))
    assert [(v.constraint, v.task_id) for v in violations] == [("max_range", "B/0")]
    assert "B/0" not in done and "B/1" not in done and "A/1" in done


def test_resource_overuse(chain: Mission, with_vehicle) -> None:
    mission = with_vehicle(chain, 1, resources={"ammo": 1})
    violations, _ = check(mission, schedule(mission, GOOD, "hand"))
    assert [(v.constraint, v.task_id) for v in violations] == [("resource", "B/1")]


def test_missing_resource_counts_as_zero(chain: Mission, with_vehicle) -> None:
    mission = with_vehicle(chain, 1, resources={})
    kinds = _kinds(mission, schedule(mission, GOOD, "hand"))
    assert kinds == {"resource"}


def test_assigned_twice(chain: Mission, with_vehicle) -> None:
    mission = with_vehicle(chain, 1, resources={"ammo": 3})
    plan = schedule(mission, {1: ["A/0", "B/0"], 2: ["A/1", "B/1", "A/1"]}, "hand")
    assert _kinds(mission, plan) == {"assigned_once"}
    assert "A/1" not in check(mission, plan)[1]


def test_precedence_cycle(chain: Mission) -> None:
    plan = schedule(chain, {1: ["B/0", "A/0"], 2: ["B/1", "A/1"]}, "hand")
    assert plan.unscheduled == []
    cyclic = schedule(chain, {1: ["B/1", "A/0"], 2: ["A/1", "B/0"]}, "hand")
    assert "precedence" in _kinds(chain, cyclic)
    assert check(chain, cyclic)[1] == set()


def test_successor_without_predecessor(chain: Mission) -> None:
    plan = Plan(method="hand", routes=[
        VehicleRoute(vehicle_id=2, tasks=[
            PlannedTask(task_id="A/1", target_id="A", kind="strike", position=(10, 0, 0),
                        arrive_s=5, start_s=5, end_s=6)])])
    violations, done = check(chain, plan)
    assert ("precedence", "A/1") in {(v.constraint, v.task_id) for v in violations}
    assert done == set()


def _tamper(plan: Plan, vehicle_id: int, index: int, **times: float) -> Plan:
    routes = []
    for route in plan.routes:
        tasks = list(route.tasks)
        if route.vehicle_id == vehicle_id:
            tasks[index] = tasks[index].model_copy(update=times)
        routes.append(route.model_copy(update={"tasks": tasks}))
    return plan.model_copy(update={"routes": routes})


def test_start_before_predecessor_ends(chain: Mission) -> None:
    plan = _tamper(schedule(chain, GOOD, "hand"), 2, 0, start_s=6.0, end_s=7.0)
    violations, done = check(chain, plan)
    assert [(v.constraint, v.task_id) for v in violations] == [("precedence", "A/1")]
    assert "A/1" not in done


def test_start_before_arrival(chain: Mission) -> None:
    plan = _tamper(schedule(chain, GOOD, "hand"), 1, 0, start_s=2.0, end_s=16.0)
    assert _kinds(chain, plan) == {"timing"}


def test_too_short_service(chain: Mission) -> None:
    plan = _tamper(schedule(chain, GOOD, "hand"), 1, 1, end_s=27.0)
    assert _kinds(chain, plan) == {"timing"}


def test_unassigned_is_reported_but_not_a_hard_violation(chain: Mission) -> None:
    plan = schedule(chain, {1: ["A/0"], 2: ["A/1"]}, "hand")
    violations, done = check(chain, plan)
    assert {v.task_id for v in violations} == {"B/0", "B/1"}
    assert hard_violations(violations) == []
    metrics = score(chain, plan)
    assert metrics["constraints_ok"] is True and metrics["all_assigned"] is False
    assert metrics["completion_rate"] == pytest.approx(0.5)
    assert done == {"A/0", "A/1"}


def test_unknown_vehicle(chain: Mission) -> None:
    plan = Plan(method="hand", routes=[VehicleRoute(vehicle_id=9)])
    assert "unknown_vehicle" in _kinds(chain, plan)


def test_dropping_hard_task_cannot_raise_matching(chain: Mission) -> None:
    full = score(chain, schedule(chain, GOOD, "hand"))
    dropped = score(chain, schedule(chain, {1: ["A/0", "B/0"], 2: ["A/1"]}, "hand"))
    assert dropped["matching_degree"] < full["matching_degree"]
    assert dropped["matching_degree_done"] > full["matching_degree_done"]
