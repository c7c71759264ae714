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
from collections.abc import Callable

from ortools.constraint_solver import pywrapcp, routing_enums_pb2
from ortools.util import optional_boolean_pb2

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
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
GLS_LAMBDA = 0.5
"""Guided local search penalty factor (OR-Tools' default 0.1 stalls on these models)."""
EXTRA_OPERATORS = ("use_relocate_and_make_active", "use_extended_swap_active",
                   "use_inactive_lns", "use_global_cheapest_insertion_expensive_chain_lns",
                   "use_local_cheapest_insertion_close_nodes_lns")
"""Operators beyond the defaults, for inserting whole chains that are left out."""
"""Resource dimension units per unit of resource."""


def _hint(problem: Problem, deadline: Deadline) -> Routes:
    """The ``game`` allocator's best equilibrium within a tenth of the budget."""
    from missions.allocators.game import equilibria

    found = equilibria(problem, random.Random(0), Deadline(HINT_SHARE * deadline.left()))
    return [list(r) for r in found[0][1]]


def solve(
    problem: Problem, deadline: Deadline
) -> tuple[Routes, dict[str, float | int | str | bool]]:
    """Build and solve the routing model within ``deadline``."""
    p = problem
    n, vehicles = p.n, p.n_vehicles
    hint = _hint(p, deadline)
    end = n + vehicles
    manager = pywrapcp.RoutingIndexManager(end + 1, vehicles,
                                           [n + i for i in range(vehicles)], [end] * vehicles)
    model = pywrapcp.RoutingModel(manager)
    # matrices indexed by node (tasks, starts, the shared end): no Python callbacks in the search
    nodes = end + 1

    def matrix(value: Callable[[int, int, int], int], i: int = 0) -> list[list[int]]:
        return [[0 if v >= n or u == end or u == v else value(i, u, v) for v in range(nodes)]
                for u in range(nodes)]

    def arc_cost(i: int, u: int, v: int) -> int:
        return round(COST * (p.w_dist * p.dist[u][v] + p.w_match * (1 - p.match[i][v])))

    def flight_ms(i: int, u: int, v: int) -> int:
        return math.ceil(TIME_SCALE * p.dist[u][v] / p.speed[i])

    for i in range(vehicles):
        model.SetArcCostEvaluatorOfVehicle(model.RegisterTransitMatrix(matrix(arc_cost, i)), i)

    dist = matrix(lambda _, u, v: math.ceil(DIST_SCALE * p.dist[u][v]))
    model.AddDimensionWithVehicleCapacity(
        model.RegisterTransitMatrix(dist), 0,
        [math.floor(DIST_SCALE * r) for r in p.max_range], True, "distance")
    for name in sorted({r for r in p.resource if r is not None}):
        use = [round(RES_SCALE * p.use[j]) if j < n and p.resource[j] == name else 0
               for j in range(nodes)]
        model.AddDimensionWithVehicleCapacity(
            model.RegisterUnaryTransitVector(use), 0,
            [int(RES_SCALE * c.get(name, 0.0)) for c in p.capacity], True, f"res_{name}")

    horizon = int(TIME_SCALE * (sum(p.service) + sum(
        r / s for r, s in zip(p.max_range, p.speed, strict=True)))) + 1
    time_callbacks = []
    for i in range(vehicles):
        flight = matrix(flight_ms, i)
        for u in range(n):  # the service at the node left
            flight[u] = [t + round(TIME_SCALE * p.service[u]) for t in flight[u]]
        time_callbacks.append(model.RegisterTransitMatrix(flight))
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
    params.time_limit.FromMilliseconds(max(10, int(1000 * deadline.left())))
    model.CloseModelWithParameters(params)
    initial = model.ReadAssignmentFromRoutes(hint, True)
    status: dict[str, float | int | str | bool] = {"hinted": initial is not None}
    if initial is not None:
        solution = model.SolveFromAssignmentWithParameters(initial, params)
    else:
        solution = model.SolveWithParameters(params)
    status["routing_status"] = int(model.status())
    if solution is None:
        return hint, status
    routes = [_read(manager, model, solution, i, n) for i in range(vehicles)]
    found, given = p.evaluate(routes), p.evaluate(hint)
    if found is None or (given is not None and given.key > found.key):
        status["kept_hint"] = True
        return hint, status
    return routes, status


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
def routing(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None) -> Allocation:
    """OR-Tools routing with cross-vehicle precedence (see the module docstring)."""
    deadline = Deadline(time_limit_s, default_s=5.0)
    problem = Problem(mission)
    routes, info = solve(problem, deadline)
    info["repaired"] = repair(problem, routes)
    return Allocation(problem.to_assignment(routes), info)
