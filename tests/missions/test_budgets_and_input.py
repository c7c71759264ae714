"""Bad numbers are refused up front, iteration budgets are reproducible, undone work is named."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from missions import cli_commands
from missions.allocators import ITERATIVE, allocate, allocator_names
from missions.allocators.budget import Deadline
from missions.model import Mission, Target, Task, Vehicle
from missions.scenarios import paper_scenario, save_mission, waypoint_pool
from missions.undone import REASONS


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["position", "max_range_m", "cruise_speed_mps", "resources"])
def test_non_finite_numbers_are_refused_with_the_field(bad: float, field: str) -> None:
    vehicle = {"id": 1, "position": [0.0, 0.0, 10.0]}
    if field == "position":
        vehicle["position"] = [bad, 0.0, 10.0]
    elif field == "resources":
        vehicle["resources"] = {"ammo": bad}
    else:
        vehicle[field] = bad
    with pytest.raises(ValidationError) as excinfo:
        Mission.model_validate({"vehicles": [vehicle], "waypoints": [[1.0, 2.0, 10.0]]})
    assert any(field in map(str, e["loc"]) for e in excinfo.value.errors())


def test_non_finite_target_position_is_refused() -> None:
    with pytest.raises(ValidationError, match="finite"):
        Target(id="T", position=(0.0, math.nan, 10.0))


@pytest.mark.parametrize("limit", [0.0, -1.0, math.nan, math.inf])
def test_bad_time_limits_are_refused(limit: float) -> None:
    with pytest.raises(ValueError, match="time limit"):
        allocate(paper_scenario("small", 0), "hungarian", time_limit_s=limit)


@pytest.mark.parametrize("count", [0, -3])
def test_bad_iteration_budgets_are_refused(count: int) -> None:
    with pytest.raises(ValueError, match="iteration budget"):
        allocate(paper_scenario("small", 0), "ga", iterations=count)


def test_iteration_budget_on_a_method_without_one_is_refused() -> None:
    assert {"ga", "pso", "mopso", "game", "lns"} <= ITERATIVE <= set(allocator_names())
    with pytest.raises(ValueError, match="no iteration budget"):
        allocate(paper_scenario("small", 0), "hungarian", iterations=5)


def test_cli_refuses_a_zero_time_limit(tmp_path, capsys) -> None:
    path = tmp_path / "m.json"
    save_mission(paper_scenario("small", 0), path)
    assert cli_commands.main(["allocate", str(path), "--method", "hungarian",
                              "--time-limit", "0"]) == 2
    assert "time limit" in capsys.readouterr().err


@pytest.mark.parametrize("method", ["lns", "ga", "game"])
def test_iteration_budget_gives_the_same_plan_twice(method: str) -> None:
    mission = paper_scenario("medium", 2)
    first = allocate(mission, method, seed=5, iterations=60)
    second = allocate(mission, method, seed=5, iterations=60)
    assert first.assignment() == second.assignment()
    assert first.metrics["constraints_ok"]


@pytest.mark.parametrize(("method", "iterations"), [("reference", 30), ("routing", 80)])
def test_solver_iteration_budget_gives_the_same_plan_three_times(method: str,
                                                                  iterations: int) -> None:
    mission = paper_scenario("small", 1)
    plans = [allocate(mission, method, seed=3, iterations=iterations) for _ in range(3)]
    assert all(p.assignment() == plans[0].assignment() for p in plans)
    assert all(p.metrics["constraints_ok"] for p in plans)


@pytest.mark.parametrize("method", ["mtsp", "mtsp_makespan"])
def test_mtsp_iteration_budget_gives_the_same_routes_three_times(method: str) -> None:
    pool = waypoint_pool(30, 4, 1)
    plans = [allocate(pool, method, iterations=60) for _ in range(3)]
    assert all(p.assignment() == plans[0].assignment() for p in plans)
    assert plans[0].metrics["completion_rate"] == 1.0


def test_reference_hint_is_chosen_and_reported() -> None:
    mission = paper_scenario("small", 0)
    for hint in ("none", "hungarian", "auto"):
        plan = allocate(mission, "reference", iterations=20, options={"hint": hint})
        assert plan.info["hint"] == (hint if hint != "auto" else "game")
        assert plan.metrics["constraints_ok"]
    with pytest.raises(ValueError, match="unknown reference hint"):
        allocate(mission, "reference", iterations=5, options={"hint": "oracle"})
    with pytest.raises(ValueError, match="takes no option hint"):
        allocate(mission, "lns", iterations=5, options={"hint": "none"})


def test_iteration_budget_is_counted() -> None:
    deadline = Deadline(None, iterations=3)
    assert [deadline.expired() for _ in range(5)] == [False, False, False, True, True]
    assert math.isinf(deadline.limit_s) and deadline.progress() == 1.0


def test_unreachable_tasks_are_named_with_their_reason(tmp_path, capsys) -> None:
    mission = Mission(
        vehicles=[Vehicle(id=1, capabilities={"recon": 1.0, "strike": 1.0}, max_range_m=50.0,
                          resources={"ammo": 1.0}, position=(0.0, 0.0, 10.0))],
        targets=[
            Target(id="near", position=(10.0, 0.0, 10.0), tasks=[
                Task(kind="recon"), Task(kind="strike", resource="ammo", resource_use=2.0)]),
            Target(id="far", position=(900.0, 0.0, 10.0), tasks=[Task(kind="recon")]),
        ])
    for method in ("hungarian", "lns", "gmp_drl"):
        plan = allocate(mission, method, time_limit_s=0.5)
        assert plan.undone == {"near/1": "no resources", "far/0": "out of range"}, method
    assert set(plan.undone.values()) <= set(REASONS)
    path = tmp_path / "m.json"
    save_mission(mission, path)
    assert cli_commands.main(["allocate", str(path), "--method", "hungarian"]) == 0
    err = capsys.readouterr().err
    assert "2 of 3 tasks left undone" in err and "far/0 (out of range)" in err
