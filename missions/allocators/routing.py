"""``routing``: the whole problem as an OR-Tools routing model, the classic baseline.

One routing vehicle per UAV, starting at its start position, with an open end
(a shared dummy end node, free to reach). The model:

* type matching: each task's allowed vehicles are those that could do it
  alone (the domain of its vehicle variable);
* range: a distance dimension [cm, rounded up] capped per vehicle by its
  max range; resources: one dimension per resource [1/1000 units], capped
  per vehicle by what it carries;
* time: a dimension [ms] whose transit is the service at the node left plus
  the flight at that vehicle's speed, with slack (waits) allowed; a task's
  cumul is its start. Chain precedence across vehicles is a side constraint
  on the cumuls, ``start(pred) + service(pred) <= start(task)``, and a task
  can be done only if its predecessor is (``ActiveVar``);
* cost: ``U`` as a minimisation, in per-vehicle arc costs: the distance
  term, the time term of the flight and of the service at the node left
  (so a vehicle's arcs sum to its finish time without waits) and the
  matching shortfall ``w_match * (1 - match)`` of the task reached; a
  dropped task costs :data:`DROP_PENALTY` (a whole unit of ``U``, so the
  most tasks come first, as in every other ranking here). Waits are not
  costed: with a span cost on the time dimension (which would count them)
  OR-Tools 9.15 returned solutions that break the range dimension once the
  precedence side constraints are in, so the model leaves it out.

Parallel cheapest insertion builds the first solution, guided local search
improves it until the time limit. The routes are re-timed and scored by
:mod:`missions.evaluate` (earliest starts, so the model's spare waits vanish).
"""

from __future__ import annotations

import math

from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.allocators.mtsp import _read, _resources
from missions.evaluate import Problem, Routes
from missions.model import Mission

COST = 10**9
"""Cost units per unit of ``U``."""
DROP_PENALTY = COST
"""Cost of leaving a task undone."""
DIST_SCALE = 100
"""Centimetres per metre in the distance dimension."""
TIME_SCALE = 1000
"""Milliseconds per second in the time dimension."""


def solve(
    problem: Problem, deadline: Deadline
) -> tuple[Routes, dict[str, float | int | str | bool]]:
    """Build and solve the routing model within ``deadline``."""
    p = problem
    n, vehicles = p.n, p.n_vehicles
    end = n + vehicles
    manager = pywrapcp.RoutingIndexManager(end + 1, vehicles,
                                           [n + i for i in range(vehicles)], [end] * vehicles)
    model = pywrapcp.RoutingModel(manager)
    keep: list[object] = []  # callbacks must outlive the solve

    for i in range(vehicles):
        def arc_cost(a: int, b: int, i: int = i) -> int:
            u, v = manager.IndexToNode(a), manager.IndexToNode(b)
            here = p.service[u] if u < n else 0.0
            if v >= n or u == end:
                return round(COST * p.w_time * here)
            fly = p.dist[u][v] / p.speed[i]
            return round(COST * (p.w_dist * p.dist[u][v] + p.w_match * (1 - p.match[i][v])
                                 + p.w_time * (here + fly)))
        keep.append(arc_cost)
        model.SetArcCostEvaluatorOfVehicle(model.RegisterTransitCallback(arc_cost), i)

    def dist(a: int, b: int) -> int:
        u, v = manager.IndexToNode(a), manager.IndexToNode(b)
        return 0 if v >= n or u == end else math.ceil(DIST_SCALE * p.dist[u][v])
    keep.append(dist)
    model.AddDimensionWithVehicleCapacity(
        model.RegisterTransitCallback(dist), 0,
        [math.floor(DIST_SCALE * r) for r in p.max_range], True, "distance")
    _resources(p, manager, model)

    horizon = int(TIME_SCALE * (sum(p.service) + sum(
        r / s for r, s in zip(p.max_range, p.speed, strict=True)))) + 1
    time_callbacks = []
    for i in range(vehicles):
        def transit(a: int, b: int, i: int = i) -> int:
            u, v = manager.IndexToNode(a), manager.IndexToNode(b)
            here = round(TIME_SCALE * p.service[u]) if u < n else 0
            if v >= n or u == end:
                return here
            return here + math.ceil(TIME_SCALE * p.dist[u][v] / p.speed[i])
        keep.append(transit)
        time_callbacks.append(model.RegisterTransitCallback(transit))
    model.AddDimensionWithVehicleTransits(time_callbacks, horizon, horizon, True, "time")
    time = model.GetDimensionOrDie("time")

    solver = model.solver()
    for j in range(n):
        index = manager.NodeToIndex(j)
        model.VehicleVar(index).SetValues([-1, *p.compatible[j]])
        model.AddDisjunction([index], DROP_PENALTY)
        if p.pred[j] >= 0:
            before = manager.NodeToIndex(p.pred[j])
            solver.Add(model.ActiveVar(index) <= model.ActiveVar(before))
            solver.Add(time.CumulVar(before) + round(TIME_SCALE * p.service[p.pred[j]])
                       <= time.CumulVar(index))
        model.AddVariableMinimizedByFinalizer(time.CumulVar(index))

    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = (
        routing_enums_pb2.FirstSolutionStrategy.PARALLEL_CHEAPEST_INSERTION)
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    params.fallback_to_cp_sat_size_threshold = 0
    params.time_limit.FromMilliseconds(max(10, int(1000 * deadline.left())))
    solution = model.SolveWithParameters(params)
    status: dict[str, float | int | str | bool] = {"routing_status": int(model.status())}
    if solution is None:
        return [[] for _ in range(vehicles)], status
    return [_read(manager, model, solution, i, n) for i in range(vehicles)], status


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
