"""The learned allocators' decoding: look-ahead, repair, re-decoding (allocators.inference)."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from missions.allocators import allocate
from missions.allocators.budget import Deadline
from missions.allocators.dqn import QNetwork, load_network, rollout
from missions.allocators.drl import weights_dir
from missions.allocators.inference import decode, ejection_chains, repair
from missions.checker import check
from missions.evaluate import Problem
from missions.model import Mission, Target, Task, Vehicle
from missions.plan import schedule
from missions.scenarios import paper_scenario, sized_scenario


def _lowest_index_network() -> QNetwork:
    """A real network with every weight zero: all Q-values tie, so vehicle 0 always wins."""
    net = QNetwork(hidden=8)
    with torch.no_grad():
        for param in net.parameters():
            param.zero_()
    return net.eval()


def _stranding_mission() -> Mission:
    """Two 'visit' targets; vehicle 1 (index 0) can do either but has fuel for one only.

    Vehicle 2 reaches the near target only (12 m of range, the far one is 20 m
    out). Giving the near target to vehicle 1, the choice of a network that
    prefers it, leaves the far target with no vehicle at all.
    """
    visit = Task(kind="visit", resource="fuel", resource_use=4.0)
    return Mission(
        vehicles=[
            Vehicle(id=1, capabilities={"visit": 1.0}, resources={"fuel": 5.0},
                    max_range_m=100.0, position=(0.0, 0.0, 10.0)),
            Vehicle(id=2, capabilities={"visit": 1.0}, resources={"fuel": 5.0},
                    max_range_m=12.0, position=(0.0, 0.0, 10.0)),
        ],
        targets=[Target(id="near", position=(10.0, 0.0, 10.0), tasks=[visit]),
                 Target(id="far", position=(20.0, 0.0, 10.0), tasks=[visit])],
    )


def _checker_valid(mission: Mission, routes: list[list[int]]) -> set[str]:
    plan = schedule(mission, Problem(mission).to_assignment(routes), "decoded")
    violations, done = check(mission, plan)
    assert [v for v in violations if v.constraint != "unassigned"] == []
    return done


def test_greedy_strands_a_task_that_the_look_ahead_keeps() -> None:
    mission, net = _stranding_mission(), _lowest_index_network()
    problem = Problem(mission)
    plain, plain_undone = rollout(net, problem)
    assert plain == [[0], []] and set(plain_undone) == {1}  # the greedy choice strands 'far'
    routes, undone, repaired = decode(net, problem)
    assert routes == [[1], [0]] and undone == {} and repaired == []
    assert _checker_valid(mission, routes) == {"near/0", "far/0"}


def test_repair_moves_a_task_out_of_the_way() -> None:
    problem = Problem(_stranding_mission())
    routes = [[0], []]  # vehicle 1 spent its fuel on 'near'; 'far' fits nowhere as it is
    assert repair(problem, routes) == [1]
    assert routes == [[1], [0]]
    assert problem.evaluate(routes) is not None


def test_ejection_chains_stop_once_the_deadline_has_passed() -> None:
    problem = Problem(_stranding_mission())
    routes = [[0], []]
    assert len(list(ejection_chains(problem, routes, 1, 1, frozenset()))) == 1
    spent = Deadline(1e-9)
    assert spent.timed_out()
    assert list(ejection_chains(problem, routes, 1, 1, frozenset(), spent)) == []


def test_repair_leaves_an_impossible_task_undone() -> None:
    mission = _stranding_mission()
    vehicles = [mission.vehicles[0].model_copy(update={"resources": {"fuel": 3.0}}),
                mission.vehicles[1]]
    problem = Problem(mission.model_copy(update={"vehicles": vehicles}))
    routes: list[list[int]] = [[], [0]]  # 'far' needs 4 fuel: only vehicle 1 reaches it, with 3
    assert repair(problem, routes) == []
    assert routes == [[], [0]]


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([(3, 3), (4, 6), (6, 5), (8, 8)]),
       st.integers(0, 2**31))
def test_decoding_never_admits_an_infeasible_plan(seed: int, size: tuple[int, int],
                                                  weights_seed: int) -> None:
    mission = sized_scenario(*size, seed)
    problem = Problem(mission)
    torch.manual_seed(weights_seed)
    net = QNetwork(hidden=16).eval()  # random weights: choices the shipped ones would not make
    routes, undone, repaired = decode(net, problem)
    done = _checker_valid(mission, routes)
    assert problem.evaluate(routes) is not None
    ids = {s.id for s in problem.specs}
    assert {problem.specs[j].id for j in undone} == ids - done
    assert {problem.specs[j].id for j in repaired} <= done


@pytest.mark.parametrize("method", ["gmp_drl", "drl"])
def test_decoding_is_deterministic(method: str) -> None:
    mission = paper_scenario("large", 1)
    a = allocate(mission, method, seed=0)
    b = allocate(mission, method, seed=5)
    assert a.assignment() == b.assignment()
    assert a.info == b.info


@pytest.mark.parametrize("seed", range(5))
def test_gmp_drl_completes_the_benchmark_instances(seed: int) -> None:
    """Medium and large instances of the benchmark, all proven completable by the reference."""
    net = load_network(weights_dir() / "gmp_drl.pt")
    for scale in ("medium", "large"):
        mission = paper_scenario(scale, seed)
        problem = Problem(mission)
        routes, undone, _ = decode(net, problem)
        assert undone == {}, (scale, seed, undone)
        assert _checker_valid(mission, routes) == {s.id for s in problem.specs}


def test_repaired_tasks_are_named_in_the_plan() -> None:
    """On this instance the look-ahead rollout strands the last target; the repair places it."""
    plan = allocate(paper_scenario("large", 1), "gmp_drl", seed=0)
    repaired = str(plan.info["repaired"]).split(", ")
    assert plan.info["repaired_count"] == len(repaired) > 0
    assigned = {t for tasks in plan.assignment().values() for t in tasks}
    assert set(repaired) <= assigned
    assert plan.undone == {} and plan.metrics["constraints_ok"]
