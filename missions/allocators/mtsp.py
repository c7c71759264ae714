"""``mtsp`` and ``mtsp_makespan``: whole-route planning of waypoint pools with OR-Tools.

Multi-vehicle routing (open routes: each vehicle starts where it is and ends
anywhere) minimising the total distance (``mtsp``) or, through a global span
cost on the distance dimension, the longest route (``mtsp_makespan``). Type
matching, max range and resources are routing constraints; a task that fits
nowhere is dropped (a disjunction with a large penalty). Pools of
``SPLIT_FROM`` tasks or more start from one giant tour optimally split among
the vehicles (:func:`missions.allocators.tour_split.split`), then routing
improves it for the rest of the budget.

Routing has no notion of waits across vehicles, so missions with task chains
are refused (use ``lns``). :func:`insert_waypoints` adds waypoints that arrive
mid-mission: cheapest insertion into the current routes, then improvement.
"""

from __future__ import annotations

from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from missions.allocators import register
from missions.allocators.budget import Deadline, routing_limits
from missions.allocators.tour_split import giant_tour, split
from missions.evaluate import Problem, Routes
from missions.model import Mission, Target
from missions.plan import Assignment, Plan

SCALE = 100
"""Routing works in integer centimetres."""
SPLIT_FROM = 200
DROP_PENALTY = 10**9


def _refuse_chains(problem: Problem) -> None:
    if any(p >= 0 for p in problem.pred):
        raise ValueError("mtsp plans waypoint pools; missions with task chains need "
                         "another method (e.g. lns)")


def route(problem: Problem, deadline: Deadline, makespan: bool, initial: Routes | None) -> Routes:
    """Solve the routing model within ``deadline``, optionally from ``initial`` routes."""
    _refuse_chains(problem)
    n, vehicles = problem.n, problem.n_vehicles
    end = n + vehicles
    manager = pywrapcp.RoutingIndexManager(end + 1, vehicles,
                                           [n + i for i in range(vehicles)], [end] * vehicles)
    model = pywrapcp.RoutingModel(manager)

    def cost(a: int, b: int) -> int:
        u, v = manager.IndexToNode(a), manager.IndexToNode(b)
        return 0 if v == end or u == end else round(SCALE * problem.dist[u][v])

    callback = model.RegisterTransitCallback(cost)
    model.SetArcCostEvaluatorOfAllVehicles(callback)
    model.AddDimensionWithVehicleCapacity(
        callback, 0, [int(SCALE * r) for r in problem.max_range], True, "distance")
    if makespan:
        model.GetDimensionOrDie("distance").SetGlobalSpanCostCoefficient(100)
    _resources(problem, manager, model)
    for j in range(n):
        index = manager.NodeToIndex(j)
        if len(problem.compatible[j]) < vehicles:
            model.VehicleVar(index).SetValues([-1, *problem.compatible[j]])
        model.AddDisjunction([index], DROP_PENALTY)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    routing_limits(params, deadline)
    if initial is not None:
        model.CloseModelWithParameters(params)
        start = model.ReadAssignmentFromRoutes(initial, True)
        solution = model.SolveFromAssignmentWithParameters(start, params)
    else:
        solution = model.SolveWithParameters(params)
    if solution is None:
        return initial or [[] for _ in range(vehicles)]
    return [_read(manager, model, solution, i, n) for i in range(vehicles)]


def _resources(problem: Problem, manager: pywrapcp.RoutingIndexManager,
               model: pywrapcp.RoutingModel) -> None:
    names = sorted({r for r in problem.resource if r is not None})
    for name in names:
        def demand(index: int, name: str = name) -> int:
            j = manager.IndexToNode(index)
            return round(1000 * problem.use[j]) if j < problem.n and problem.resource[j] == name \
                else 0
        cb = model.RegisterUnaryTransitCallback(demand)
        caps = [int(1000 * c.get(name, 0.0)) for c in problem.capacity]
        model.AddDimensionWithVehicleCapacity(cb, 0, caps, True, f"res_{name}")


def _read(manager: pywrapcp.RoutingIndexManager, model: pywrapcp.RoutingModel,
          solution: pywrapcp.Assignment, i: int, n: int) -> list[int]:
    index, out = solution.Value(model.NextVar(model.Start(i))), []
    while not model.IsEnd(index):
        out.append(manager.IndexToNode(index))
        index = solution.Value(model.NextVar(index))
    return [j for j in out if j < n]


def _plan(mission: Mission, time_limit_s: float | None, makespan: bool,
          iterations: int | None) -> Assignment:
    deadline = Deadline(time_limit_s, default_s=5.0, iterations=iterations)
    problem = Problem(mission)
    _refuse_chains(problem)
    initial = None
    if problem.n >= SPLIT_FROM:
        tour = deadline.share(0.3)
        initial = split(problem, giant_tour(problem, tour), makespan)
        deadline.consume(tour)
    return problem.to_assignment(route(problem, deadline, makespan, initial))


@register("mtsp")
def mtsp(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
         iterations: int | None = None) -> Assignment:
    """Min total distance routes (see the module docstring).

    OR-tools' search is deterministic: an iteration is one solution it finds.
    """
    return _plan(mission, time_limit_s, False, iterations)


@register("mtsp_makespan")
def mtsp_makespan(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
    iterations: int | None = None,
) -> Assignment:
    """Min longest-route routes (see the module docstring)."""
    return _plan(mission, time_limit_s, True, iterations)


def insert_waypoints(
    mission: Mission, plan: Plan, new_targets: list[Target], time_limit_s: float = 1.0
) -> tuple[Mission, Assignment]:
    """Add ``new_targets`` to a running plan: cheapest insertion, then improvement.

    Returns the extended mission and its assignment; ``plan`` holds the routes
    still to fly (``mission`` with the vehicles' current positions).
    """
    extended = mission.model_copy(update={"targets": [*mission.targets, *new_targets]})
    extended = Mission.model_validate(extended.model_dump())
    problem = Problem(extended)
    routes = problem.from_assignment(plan.assignment())
    known = {j for r in routes for j in r}
    for j in range(problem.n):
        if j not in known:
            _cheapest(problem, routes, j)
    return extended, problem.to_assignment(
        route(problem, Deadline(time_limit_s), False, routes))


def _cheapest(problem: Problem, routes: Routes, j: int) -> None:
    from missions.allocators.insertion import candidates

    options = [(problem.dist[([problem.n + i, *routes[i]])[pos]][j], i, pos)
               for _, i, pos in candidates(problem, routes, j)]
    if options:
        _, i, pos = min(options)
        routes[i].insert(pos, j)
