"""Every allocator on small seeded instances; the exact reference against brute force."""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from typing import Any

import pytest

from missions.allocators import allocate, allocator_names
from missions.allocators.exact import WORKERS
from missions.allocators.mtsp import insert_waypoints
from missions.checker import check, hard_violations
from missions.evaluate import Problem
from missions.model import Mission, Target, Task, Vehicle
from missions.plan import Plan
from missions.scenarios import paper_scenario, waypoint_pool

CHAIN_METHODS = ["round_robin", "ga", "pso", "pso_std", "mopso", "game", "reference", "lns",
                 "routing"]
"""Methods that promise a plan without broken hard constraints."""
THREADS = WORKERS + 1
"""Most threads an allocator computes on at once: CP-SAT's workers and the caller."""


def _cpu(mission: Mission, method: str, **budget: Any) -> tuple[Plan, float]:
    """``allocate``'s plan, and the CPU time this process spent on it [s, all threads].

    A wall-clock budget bounds the CPU a method can use however loaded the machine is
    (a loaded machine gives it less); one that ignores its budget uses more. The
    method's own wall time on a busy machine says nothing about the method.
    """
    started = time.process_time()
    plan = allocate(mission, method, **budget)
    return plan, time.process_time() - started


@pytest.mark.parametrize("method", CHAIN_METHODS)
@pytest.mark.parametrize("seed", [0, 1])
def test_allocator_plan_passes_checker(method: str, seed: int) -> None:
    mission = paper_scenario("small", seed)
    plan, cpu_s = _cpu(mission, method, seed=seed, time_limit_s=0.5)
    violations, done = check(mission, plan)
    assert hard_violations(violations) == []
    assert plan.metrics["constraints_ok"] is True
    evaluation = Problem(mission).evaluate(Problem(mission).from_assignment(plan.assignment()))
    assert evaluation is not None
    assert evaluation.utility == pytest.approx(plan.metrics["utility"])
    assert cpu_s < THREADS * 0.5 + 2.0


def test_random_reports_what_it_breaks() -> None:
    mission = paper_scenario("medium", 0)
    plan = allocate(mission, "random", seed=3)
    violations, _ = check(mission, plan)
    assert plan.metrics["constraints_ok"] is (not hard_violations(violations))
    assert plan.metrics["violations"] == len(hard_violations(violations))


def test_seed_is_honoured() -> None:
    mission = paper_scenario("small", 2)
    assert allocate(mission, "random", seed=1).assignment() == allocate(
        mission, "random", seed=1).assignment()
    assert allocate(mission, "random", seed=1).assignment() != allocate(
        mission, "random", seed=2).assignment()


def test_time_budget_is_honoured() -> None:
    mission = paper_scenario("large", 0)
    for method in ("ga", "pso", "lns"):
        _, cpu_s = _cpu(mission, method, time_limit_s=0.3)
        assert cpu_s < 1.5, method


def _tiny() -> Mission:
    recon = Task(kind="recon", demand=0.8, resource="time", resource_use=3, duration_s=3)
    strike = Task(kind="strike", demand=0.9, resource="ammo", resource_use=1, duration_s=1)
    return Mission(
        vehicles=[
            Vehicle(id=1, capabilities={"recon": 0.6, "strike": 0.9}, resources={"time": 4,
                    "ammo": 1}, cruise_speed_mps=2, max_range_m=40, position=(0, 0, 0)),
            Vehicle(id=2, capabilities={"recon": 1.0}, resources={"time": 6},
                    cruise_speed_mps=1, max_range_m=60, position=(20, 0, 0)),
            Vehicle(id=3, capabilities={"strike": 0.5}, resources={"ammo": 2},
                    cruise_speed_mps=3, max_range_m=50, position=(0, 20, 0)),
        ],
        targets=[Target(id="A", position=(10, 5, 0), tasks=[recon, strike]),
                 Target(id="B", position=(5, 15, 0), tasks=[recon, strike]),
                 Target(id="C", position=(25, 10, 0), tasks=[recon])],
    )


def _brute_force(problem: Problem) -> tuple[int, float]:
    best = (0, -1e9)
    for owners in itertools.product(range(-1, problem.n_vehicles), repeat=problem.n):
        groups = [[j for j in range(problem.n) if owners[j] == i]
                  for i in range(problem.n_vehicles)]
        for orders in itertools.product(*(itertools.permutations(g) for g in groups)):
            e = problem.evaluate([list(o) for o in orders])
            if e is not None and e.key > best:
                best = e.key
    return best


def test_reference_equals_brute_force() -> None:
    mission = _tiny()
    problem = Problem(mission)
    done, utility = _brute_force(problem)
    plan = allocate(mission, "reference", time_limit_s=10)
    assert plan.info["proven"] is True
    assert plan.metrics["tasks_done"] == done == plan.info["max_done"]
    assert plan.metrics["utility"] == pytest.approx(utility, abs=1e-5)
    assert plan.info["utility_bound"] == pytest.approx(utility, abs=1e-4)


def test_reference_equals_brute_force_with_identical_vehicles() -> None:
    base = _tiny()
    twin = base.vehicles[2].model_copy(update={"id": 4})
    mission = base.model_copy(update={"vehicles": [*base.vehicles, twin]})
    done, utility = _brute_force(Problem(mission))
    plan = allocate(mission, "reference", time_limit_s=10)
    assert plan.info["proven"] is True
    assert plan.metrics["tasks_done"] == done
    assert plan.metrics["utility"] == pytest.approx(utility, abs=1e-5)


def test_reference_proves_small_quickly() -> None:
    for seed in (2, 4):  # one complete instance, one where tasks must be left undone
        mission = paper_scenario("small", seed)
        plan, cpu_s = _cpu(mission, "reference", seed=seed, time_limit_s=10)
        assert plan.info["proven"] is True and plan.info["max_done_proven"] is True
        assert plan.info["utility_bound"] >= plan.metrics["utility"] - 1e-9
        assert plan.info["utility_bound"] == pytest.approx(plan.metrics["utility"], abs=1e-4)
        assert cpu_s < THREADS * 3.0  # well inside the budget of THREADS * 10 s


def test_routing_repair_keeps_plans_feasible() -> None:
    from missions.allocators.routing import repair

    problem = Problem(paper_scenario("small", 0))
    too_long = [list(range(problem.n)) if i == 0 else [] for i in range(problem.n_vehicles)]
    dropped = repair(problem, too_long)
    assert dropped > 0
    assert problem.evaluate(too_long) is not None


@pytest.mark.parametrize("seed", [0, 2, 4])
def test_routing_completes_what_reference_proves_possible(seed: int) -> None:
    mission = paper_scenario("small", seed)
    ref = allocate(mission, "reference", seed=seed, time_limit_s=10)
    assert ref.info["max_done_proven"] is True
    plan = allocate(mission, "routing", seed=seed, time_limit_s=0.5)
    assert plan.metrics["constraints_ok"] is True
    assert plan.metrics["tasks_done"] == ref.metrics["tasks_done"]
    assert plan.info["repaired"] == 0


def test_long_budget_section_on_a_tiny_run(tmp_path: Path) -> None:
    from missions.bench import bench_command, run_long_budgets

    result = run_long_budgets(tmp_path, seeds=1, budgets={"small": (0.2,)},
                              reference_time_s=2, progress=False)
    methods = {(r["method"], r["budget_s"]) for r in result["runs"]}
    assert methods == {("reference", 2), ("routing", 0.2), ("lns", 0.2)}
    gaps = [r["gap_best"] for r in result["runs"] if "gap_best" in r]
    assert min(gaps) == pytest.approx(0.0)
    assert all(g >= -1e-9 for g in gaps)
    assert all(r.get("gap_best_vs") == "short" for r in result["runs"] if "gap_best" not in r)
    text = (tmp_path / "long_budgets.md").read_text()
    assert text.startswith(f"Produced by `{bench_command(tmp_path, 1, long_budgets=True)}`")
    assert "| small | 0.2 | routing | 1 |" in text
    assert (tmp_path / "long_budgets.json").exists()


def test_lns_reaches_reference_on_small() -> None:
    """An iteration budget (the search alone, 2.5 times what it needs): the same on any machine."""
    mission = paper_scenario("small", 0)
    ref = allocate(mission, "reference", time_limit_s=10).metrics
    best = allocate(mission, "lns", iterations=5000).metrics
    assert best["tasks_done"] == ref["tasks_done"]
    assert best["utility"] >= ref["utility"] - 1e-4


def test_all_registered_methods_run_on_a_pool() -> None:
    mission = waypoint_pool(12, 3, 0)
    for method in allocator_names():
        plan = allocate(mission, method, time_limit_s=0.3)
        assert plan.metrics["constraints_ok"] or method == "random", method


def test_mtsp_beats_hungarian_on_a_pool() -> None:
    mission = waypoint_pool(40, 4, 1)
    greedy = allocate(mission, "hungarian").metrics["total_distance_m"]
    routed = allocate(mission, "mtsp", time_limit_s=1.0).metrics
    assert routed["completion_rate"] == 1.0
    assert routed["total_distance_m"] < greedy


def test_mtsp_refuses_chains() -> None:
    with pytest.raises(ValueError, match="task chains"):
        allocate(paper_scenario("small", 0), "mtsp", time_limit_s=0.2)


def test_mtsp_tour_then_split_on_large_pool() -> None:
    # mtsp has no iteration budget, and its giant tour gets 30% of the time: 3 s leaves it
    # enough on a machine busy enough that 1 s did not.
    plan = allocate(waypoint_pool(200, 5, 0), "mtsp", time_limit_s=3.0)
    assert plan.metrics["completion_rate"] == 1.0 and plan.metrics["constraints_ok"]


def test_insert_waypoints_mid_mission() -> None:
    mission = waypoint_pool(10, 2, 0)
    plan = allocate(mission, "mtsp", time_limit_s=0.3)
    extra = [Target(id="late1", position=(500, 500, 10)), Target(id="late2", position=(10, 10, 10))]
    extended, assignment = insert_waypoints(mission, plan, extra, time_limit_s=0.3)
    ids = sorted(t for ts in assignment.values() for t in ts)
    assert ids == sorted(s.id for s in extended.task_specs())
    assert "late1/0" in ids and "late2/0" in ids


@pytest.mark.parametrize("method", ["ga", "pso", "pso_std", "mopso", "game", "lns", "routing",
                                    "reference"])
def test_search_puts_completion_before_utility(method: str) -> None:
    """Doing B costs a 600 m detour for a poor match: U falls from 0.25 to 0.05, yet one more
    task is done, so every search must take it."""
    recon = Task(kind="recon", demand=1.0)
    mission = Mission(
        vehicles=[Vehicle(id=1, capabilities={"recon": 0.05}, cruise_speed_mps=2,
                          max_range_m=700, position=(0, 0, 0)),
                  Vehicle(id=2, capabilities={"recon": 1.0}, cruise_speed_mps=2,
                          max_range_m=20, position=(0, 0, 0))],
        targets=[Target(id="A", position=(5, 0, 0), tasks=[recon]),
                 Target(id="B", position=(300, 0, 0), tasks=[recon])])
    problem = Problem(mission)
    one, two = problem.evaluate([[], [0]]), problem.evaluate([[1], [0]])
    assert one is not None and two is not None and one.utility > two.utility + 0.1
    plan = allocate(mission, method, seed=0, iterations=30)
    assert plan.metrics["tasks_done"] == 2
