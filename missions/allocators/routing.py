"""``routing``: the whole problem as an OR-Tools routing model, the classic baseline.

One routing vehicle per UAV, starting at its start position, with an open end
(a shared dummy end node, free to reach). All transits are integer matrices
(``RegisterTransitMatrix``), so the search runs without Python callbacks.

* type matching: each task's allowed vehicles are those that could do it
  alone (the domain of its vehicle variable);
* range: a distance dimension [cm; arcs rounded up, capacities rounded
  down, so the hard cap is never loosened], capped per vehicle by its max
  range (``AddDimensionWithVehicleCapacity``, start cumul fixed at 0);
  resources: one dimension per resource [1/1000 units], capped per vehicle by
  what it carries;
* time: a dimension [ms; flights rounded up] whose transit is the service at
  the node left plus the flight at that vehicle's speed, with slack (waits)
  allowed and start cumuls fixed at 0; a task's cumul is its start. Chain
  precedence across vehicles is a node precedence of the time dimension,
  ``start(pred) + service(pred) <= start(task)`` (``AddNodePrecedence``, seen
  by the search's filters), and a task can be done only if its predecessor
  is (``ActiveVar``);
* cost: ``U`` as a minimisation, the way :mod:`missions.metrics` defines it.
  Per-vehicle arc costs hold the distance term and the matching shortfall
  ``w_match * (1 - match)`` of the task reached; the time term is a span
  cost on the time dimension (a vehicle's span is its finish time, waits
  included), so the model's cost is ``gamma - U`` up to rounding. A dropped
  task costs :data:`DROP_PENALTY` (100 units of ``U``), so the most tasks come
  first, as in every other ranking here.

The matrices are built with numpy; a model whose matrices would pass
:data:`MAX_MATRIX_ENTRIES` (200 vehicles and 600 tasks need 257 million
integers) or that cannot be built within the budget is not solved, and the
``game`` plan comes back instead (``info["model"]`` says so). The model's
build counts against the time limit; OR-tools gets what is left.

The search starts from the ``game`` allocator's best equilibrium
(``ReadAssignmentFromRoutes``, within :data:`HINT_SHARE` of the budget;
parallel cheapest insertion when the hint does not fit the model), then
guided local search improves it until the time limit, with extra operators
(:data:`EXTRA_OPERATORS`) that insert left-out chains. The routes are read
from the assignment the solve returns, re-timed and scored by
:mod:`missions.evaluate` (earliest starts); the hint is kept if it scores
better. :func:`repair` stays as a safety net: with the matrices and node
precedences above it has dropped nothing on the benchmark's instances
(``info["repaired"]``).
"""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
from ortools.constraint_solver import pywrapcp, routing_enums_pb2
from ortools.util import optional_boolean_pb2

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline, routing_limits
from missions.allocators.mtsp import _read
from missions.evaluate import Problem, Routes
from missions.model import Mission

COST = 10**9
"""Cost units per unit of ``U``."""
DROP_PENALTY = 100 * COST
"""Cost of leaving a task undone (far above any difference in ``U``)."""
HINT_SHARE = 0.1
"""Share of the budget for the ``game`` plan that seeds the search."""
DIST_SCALE = 100
"""Centimetres per metre in the distance dimension."""
TIME_SCALE = 1000
"""Milliseconds per second in the time dimension."""
RES_SCALE = 1000
MAX_MATRIX_ENTRIES = 40_000_000
"""Largest model built (about 320 MB of transit matrices); 200 x 200 needs 257 million."""
GLS_LAMBDA = 0.5
"""Guided local search penalty factor (OR-Tools' default 0.1 stalls on these models)."""
EXTRA_OPERATORS = ("use_relocate_and_make_active", "use_extended_swap_active",
                   "use_inactive_lns", "use_global_cheapest_insertion_expensive_chain_lns",
                   "use_local_cheapest_insertion_close_nodes_lns")
"""Operators beyond the defaults, for inserting whole chains that are left out."""
"""Resource dimension units per unit of resource."""


def _hint(problem: Problem, deadline: Deadline, share: float = HINT_SHARE) -> Routes:
    """The ``game`` allocator's best equilibrium within ``share`` of what is left."""
    from missions.allocators.game import equilibria

    budget = deadline.share(share)
    found = equilibria(problem, random.Random(0), budget)
    deadline.consume(budget)
    return [list(r) for r in found[0][1]]


def matrix_entries(problem: Problem) -> int:
    """Integers in the model's transit matrices (two per vehicle and one shared)."""
    nodes = problem.n + problem.n_vehicles + 1
    return nodes * nodes * (2 * problem.n_vehicles + 1)


class _Matrices:
    """The transit matrices, built with numpy (see the module docstring for the units)."""

    def __init__(self, problem: Problem) -> None:
        p = self.p = problem
        n, nodes = p.n, p.n + p.n_vehicles + 1
        self.dist = np.zeros((nodes, nodes))
        self.dist[:nodes - 1, :nodes - 1] = np.asarray(p.dist)
        self.dist[:, n:] = 0.0  # into a start or the end: free
        self.dist[nodes - 1, :] = 0.0
        np.fill_diagonal(self.dist, 0.0)
        self.service = np.zeros(nodes)
        self.service[:n] = np.rint(TIME_SCALE * np.asarray(p.service))

    def distance(self) -> list[list[int]]:
        return np.ceil(DIST_SCALE * self.dist).astype(np.int64).tolist()

    def arc_cost(self, i: int) -> list[list[int]]:
        p, n = self.p, self.p.n
        shortfall = np.zeros(self.dist.shape[0])
        shortfall[:n] = 1 - np.asarray(p.match[i])
        cost = np.rint(COST * (p.w_dist * self.dist + p.w_match * shortfall[None, :]))
        cost[:, n:] = 0
        cost[-1, :] = 0
        np.fill_diagonal(cost, 0)
        return cost.astype(np.int64).tolist()

    def time(self, i: int) -> list[list[int]]:
        flight = np.ceil(TIME_SCALE * self.dist / self.p.speed[i])
        return (flight + self.service[:, None]).astype(np.int64).tolist()


def solve(
    problem: Problem, deadline: Deadline
) -> tuple[Routes, dict[str, float | int | str | bool]]:
    """Build and solve the routing model within ``deadline``.

    A model too large for memory (:data:`MAX_MATRIX_ENTRIES`) or to build
    within the budget is not solved: the hint comes back (``info["model"]``).
    """
    p = problem
    if matrix_entries(p) > MAX_MATRIX_ENTRIES:
        return _hint(p, deadline, 1.0), {"model": "too large, game plan returned"}
    hint = _hint(p, deadline)
    try:
        model, manager, params = _build(p, deadline)
    except OutOfTime:
        return hint, {"model": "not built in time, game plan returned"}
    initial = model.ReadAssignmentFromRoutes(hint, True)
    status: dict[str, float | int | str | bool] = {"hinted": initial is not None}
    routing_limits(params, deadline)
    if initial is not None:
        solution = model.SolveFromAssignmentWithParameters(initial, params)
    else:
        solution = model.SolveWithParameters(params)
    status["routing_status"] = int(model.status())
    if solution is None:
        return hint, status
    routes = [_read(manager, model, solution, i, p.n) for i in range(p.n_vehicles)]
    found, given = p.evaluate(routes), p.evaluate(hint)
    if found is None or (given is not None and given.key > found.key):
        status["kept_hint"] = True
        return hint, status
    return routes, status


class OutOfTime(Exception):
    """The model could not be built within the budget."""


def _build(p: Problem, deadline: Deadline) -> tuple[
        pywrapcp.RoutingModel, pywrapcp.RoutingIndexManager, Any]:
    """The closed routing model, its index manager and its search parameters."""
    n, vehicles = p.n, p.n_vehicles
    end = n + vehicles
    manager = pywrapcp.RoutingIndexManager(end + 1, vehicles,
                                           [n + i for i in range(vehicles)], [end] * vehicles)
    model = pywrapcp.RoutingModel(manager)
    matrices = _Matrices(p)

    def check() -> None:
        if deadline.timed_out():
            raise OutOfTime

    for i in range(vehicles):
        check()
        model.SetArcCostEvaluatorOfVehicle(model.RegisterTransitMatrix(matrices.arc_cost(i)), i)
    model.AddDimensionWithVehicleCapacity(
        model.RegisterTransitMatrix(matrices.distance()), 0,
        [math.floor(DIST_SCALE * r) for r in p.max_range], True, "distance")
    for name in sorted({r for r in p.resource if r is not None}):
        use = [round(RES_SCALE * p.use[j]) if j < n and p.resource[j] == name else 0
               for j in range(end + 1)]
        model.AddDimensionWithVehicleCapacity(
            model.RegisterUnaryTransitVector(use), 0,
            [math.floor(RES_SCALE * c.get(name, 0.0) + 1e-6) for c in p.capacity], True,
            f"res_{name}")

    horizon = int(TIME_SCALE * (sum(p.service) + sum(
        r / s for r, s in zip(p.max_range, p.speed, strict=True)))) + 1
    time_callbacks = []
    for i in range(vehicles):
        check()
        time_callbacks.append(model.RegisterTransitMatrix(matrices.time(i)))
    model.AddDimensionWithVehicleTransits(time_callbacks, horizon, horizon, True, "time")
    time = model.GetDimensionOrDie("time")
    # the finish time of each vehicle, waits included: the span of its time dimension
    time.SetSpanCostCoefficientForAllVehicles(max(1, round(COST * p.w_time / TIME_SCALE)))

    solver = model.solver()
    for j in range(n):
        index = manager.NodeToIndex(j)
        model.VehicleVar(index).SetValues([-1, *p.compatible[j]])
        model.AddDisjunction([index], DROP_PENALTY)
        if p.pred[j] >= 0:
            before = manager.NodeToIndex(p.pred[j])
            solver.Add(model.ActiveVar(index) <= model.ActiveVar(before))
            offset = round(TIME_SCALE * p.service[p.pred[j]])
            time.AddNodePrecedence(before, index, offset)
        model.AddVariableMinimizedByFinalizer(time.CumulVar(index))
    for i in range(vehicles):
        model.AddVariableMinimizedByFinalizer(time.CumulVar(model.End(i)))

    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = (
        routing_enums_pb2.FirstSolutionStrategy.PARALLEL_CHEAPEST_INSERTION)
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    params.fallback_to_cp_sat_size_threshold = 0
    params.guided_local_search_lambda_coefficient = GLS_LAMBDA
    ops = params.local_search_operators
    for name in EXTRA_OPERATORS:
        setattr(ops, name, optional_boolean_pb2.BOOL_TRUE)
    if math.isfinite(deadline.limit_s):  # set again before the solve, to what is left then
        params.time_limit.FromMilliseconds(max(10, int(1000 * deadline.left())))
    check()
    model.CloseModelWithParameters(params)
    return model, manager, params


def repair(problem: Problem, routes: Routes) -> int:
    """Make ``routes`` feasible in place; returns how many tasks were dropped.

    A safety net (see the module docstring for the case that needed it): the
    routes are cut back from their ends until type, range and resources hold,
    then tasks whose predecessor is gone are dropped.
    """
    dropped = 0
    for i, route in enumerate(routes):
        while route and not problem.route_ok(i, route):
            route.pop()
            dropped += 1
    changed = True
    while changed:
        placed = {j for r in routes for j in r}
        changed = False
        for route in routes:
            for j in [j for j in route if problem.pred[j] >= 0 and problem.pred[j] not in placed]:
                route.remove(j)
                dropped += 1
                changed = True
    if problem.evaluate(routes) is None:  # a precedence cycle: keep only what times
        dropped += sum(map(len, routes))
        for route in routes:
            route.clear()
    return dropped


@register("routing")
def routing(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
            iterations: int | None = None) -> Allocation:
    """OR-Tools routing with cross-vehicle precedence (see the module docstring).

    Under an iteration budget a tenth goes to the hint's best responses and the
    rest are solutions of OR-tools' search (its ``solution_limit``).
    """
    deadline = Deadline(time_limit_s, default_s=5.0, iterations=iterations)
    problem = Problem(mission)
    routes, info = solve(problem, deadline)
    info["repaired"] = repair(problem, routes)
    return Allocation(problem.to_assignment(routes), info)
