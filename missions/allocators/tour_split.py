"""Tour-then-split for large waypoint pools.

One giant tour through every task (OR-Tools, one vehicle, open path), then an
exact split of that tour into contiguous segments, one per vehicle in a fixed
order (vehicles sorted by where their start is nearest the tour), by dynamic
programming over (vehicle, cut position): minimising the sum of segment
lengths, or the longest segment. A segment costs the flight from the
vehicle's start to its first task plus the tour length inside it; segments
beyond a vehicle's range are not allowed.
"""

from __future__ import annotations

from ortools.constraint_solver import pywrapcp, routing_enums_pb2

from missions.allocators.budget import Deadline, routing_limits
from missions.evaluate import Problem, Routes

SCALE = 100


def giant_tour(problem: Problem, deadline: Deadline) -> list[int]:
    """An open tour through all tasks, from the task nearest the first vehicle.

    When the solver finds no tour within the budget (a loaded machine, a large
    pool), the nearest-neighbour tour is returned instead.
    """
    n = problem.n
    manager = pywrapcp.RoutingIndexManager(n + 1, 1, [n], [n])
    model = pywrapcp.RoutingModel(manager)

    def cost(a: int, b: int) -> int:
        u, v = manager.IndexToNode(a), manager.IndexToNode(b)
        return 0 if n in (u, v) else round(SCALE * problem.dist[u][v])

    model.SetArcCostEvaluatorOfAllVehicles(model.RegisterTransitCallback(cost))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    routing_limits(params, deadline)
    solution = model.SolveWithParameters(params)
    if solution is None:
        return nearest_neighbour_tour(problem)
    index, tour = solution.Value(model.NextVar(model.Start(0))), []
    while not model.IsEnd(index):
        tour.append(manager.IndexToNode(index))
        index = solution.Value(model.NextVar(index))
    return tour


def nearest_neighbour_tour(problem: Problem) -> list[int]:
    """The greedy tour from the first vehicle's start: always the nearest task left."""
    here, left, tour = problem.n, set(range(problem.n)), []
    while left:
        here = min(left, key=lambda j: (problem.dist[here][j], j))
        left.remove(here)
        tour.append(here)
    return tour


def split(problem: Problem, tour: list[int], makespan: bool) -> Routes:
    """Optimal contiguous split of ``tour`` among the vehicles (see the module docstring)."""
    n, inf = len(tour), float("inf")
    prefix = [0.0]
    for a, b in zip(tour, tour[1:], strict=False):
        prefix.append(prefix[-1] + problem.dist[a][b])
    order = sorted(range(problem.n_vehicles),
                   key=lambda i: min(range(n), key=lambda k: problem.dist[problem.n + i][tour[k]]))
    best = [0.0] + [inf] * n
    cuts: list[list[int]] = []
    for i in order:
        new, back = list(best), list(range(n + 1))
        for b in range(1, n + 1):
            for a in range(b):
                if best[a] == inf:
                    continue
                seg = problem.dist[problem.n + i][tour[a]] + prefix[b - 1] - prefix[a]
                if seg > problem.max_range[i]:
                    continue
                value = max(best[a], seg) if makespan else best[a] + seg
                if value < new[b]:
                    new[b], back[b] = value, a
        best = new
        cuts.append(back)
    routes: Routes = [[] for _ in range(problem.n_vehicles)]
    b = n
    for i, back in zip(reversed(order), reversed(cuts), strict=True):
        a = back[b]
        routes[i] = tour[a:b]
        b = a
    return routes
