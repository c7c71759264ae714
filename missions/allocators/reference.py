"""``reference``: the exact yardstick, a CP-SAT model solved lexicographically.

Per vehicle one circuit (``AddCircuit``) over its start node and the tasks it
could do (type, and a resource it carries enough of); a skipped task is a
self-loop, the arc back to the start is free (no return leg). Integer
start-time variables [cs] follow every chosen arc (start >= previous end +
flight time) and every chain link (start >= predecessor's end); a task is done
only if its predecessor is. Range and resource use are knapsacks per vehicle.

Solved in two phases within the time limit: first the maximum number of done
tasks (40% of the budget), then, with that number fixed, the maximum
utility ``U`` of :mod:`missions.metrics` (distances rounded to cm, times to
cs, so the model's ``U`` is exact to ~1e-6). ``Plan.info`` reports each
phase's status, the proven maximum of done tasks, and the bound on ``U``
(``utility_bound``; equal to the plan's ``U`` when ``proven``).
"""

from __future__ import annotations

import math

from ortools.sat.python import cp_model

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.evaluate import Problem, Routes
from missions.model import Mission

SCALE = 100
"""Centimetres per metre and centiseconds per second in the model."""
OBJ = 10**9
"""Objective units per unit of ``U``."""
WORKERS = 2


class Model:
    """The CP-SAT model of one mission (see the module docstring)."""

    def __init__(self, problem: Problem) -> None:
        self.p, self.m = problem, cp_model.CpModel()
        self.arcs: list[dict[tuple[int, int], cp_model.IntVar]] = []
        self.does = [[None] * problem.n for _ in range(problem.n_vehicles)]
        horizon = int(SCALE * (sum(problem.service) + sum(
            r / s for r, s in zip(problem.max_range, problem.speed, strict=True)))) + 1
        self.start = [self.m.new_int_var(0, horizon, f"s{j}") for j in range(problem.n)]
        self.finish = [self.m.new_int_var(0, horizon, f"f{i}") for i in range(problem.n_vehicles)]
        self.done = [self.m.new_bool_var(f"d{j}") for j in range(problem.n)]
        for i in range(problem.n_vehicles):
            self._vehicle(i)
        for j in range(problem.n):
            takers = [self.does[i][j] for i in range(problem.n_vehicles)
                      if self.does[i][j] is not None]
            self.m.add(sum(takers) == self.done[j])
            if problem.pred[j] >= 0:
                pred = problem.pred[j]
                self.m.add_implication(self.done[j], self.done[pred])
                self.m.add(self.start[j] >= self.start[pred] + self._service(pred)).only_enforce_if(
                    self.done[j])

    def _service(self, j: int) -> int:
        return round(SCALE * self.p.service[j])

    def _vehicle(self, i: int) -> None:
        p, m = self.p, self.m
        tasks = [j for j in range(p.n) if i in p.compatible[j]]
        depot = p.n + i
        nodes = {depot: 0, **{j: k + 1 for k, j in enumerate(tasks)}}
        arcs: dict[tuple[int, int], cp_model.IntVar] = {}
        circuit = [(0, 0, m.new_bool_var(f"idle{i}"))]
        for j in tasks:
            skip = m.new_bool_var(f"skip{i}_{j}")
            self.does[i][j] = ~skip
            circuit.append((nodes[j], nodes[j], skip))
        for a in [depot, *tasks]:
            for b in [*tasks, depot]:
                if a == b:
                    continue
                lit = m.new_bool_var(f"x{i}_{a}_{b}")
                arcs[a, b] = lit
                circuit.append((nodes[a], nodes[b], lit))
                if b != depot:
                    ready = 0 if a == depot else self.start[a] + self._service(a)
                    fly = math.ceil(SCALE * p.dist[a][b] / p.speed[i])
                    m.add(self.start[b] >= ready + fly).only_enforce_if(lit)
                elif a != depot:
                    m.add(self.finish[i] >= self.start[a] + self._service(a)).only_enforce_if(lit)
        m.add_circuit(circuit)
        length = sum(math.ceil(SCALE * p.dist[a][b]) * lit for (a, b), lit in arcs.items()
                     if b != depot)
        m.add(length <= int(SCALE * p.max_range[i]))
        for name, amount in p.capacity[i].items():
            use = [round(1000 * p.use[j]) * self.does[i][j] for j in tasks
                   if p.resource[j] == name]
            if use:
                m.add(sum(use) <= math.floor(1000 * amount + 1e-6))
        self.arcs.append(arcs)

    def utility(self) -> cp_model.LinearExpr:
        """``OBJ * U`` as an integer expression."""
        p = self.p
        terms = [round(OBJ * p.w_match * p.match[i][j]) * self.does[i][j]
                 for i in range(p.n_vehicles) for j in range(p.n) if self.does[i][j] is not None]
        terms += [-round(OBJ * p.w_dist * p.dist[a][b]) * lit
                  for arcs in self.arcs for (a, b), lit in arcs.items() if b < p.n]
        terms += [-round(OBJ * p.w_time / SCALE) * f for f in self.finish]
        return sum(terms)

    def hint(self, routes: Routes) -> None:
        """Suggest ``routes`` to the solver as a starting solution."""
        self.m.clear_hints()
        for i, arcs in enumerate(self.arcs):
            chosen = set(zip([self.p.n + i, *routes[i]], [*routes[i], self.p.n + i],
                             strict=True))
            for key, lit in arcs.items():
                self.m.add_hint(lit, key in chosen)
        for j in range(self.p.n):
            self.m.add_hint(self.done[j], any(j in r for r in routes))

    def routes(self, solver: cp_model.CpSolver) -> Routes:
        """The chosen routes, read off the arcs."""
        out = []
        for i, arcs in enumerate(self.arcs):
            here, route = self.p.n + i, []
            nxt = {a: b for (a, b), lit in arcs.items() if solver.boolean_value(lit)}
            while nxt.get(here, self.p.n + i) != self.p.n + i:
                here = nxt[here]
                route.append(here)
            out.append(route)
        return out


def solve(
    mission: Mission, deadline: Deadline, seed: int = 0, hint: Routes | None = None
) -> tuple[Routes, dict[str, float | int | str | bool]]:
    """Lexicographic solve within ``deadline``; the routes and what the solver proved."""
    problem = Problem(mission)
    model = Model(problem)
    if hint is not None:
        model.hint(hint)
    count = sum(model.done)
    model.m.maximize(count)
    first = _solver(seed, 0.4 * deadline.left())
    status1 = first.solve(model.m)
    if status1 not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return [[] for _ in range(problem.n_vehicles)], {"status": first.status_name(status1)}
    best_count = round(first.objective_value)
    model.hint(model.routes(first))
    model.m.add(count >= best_count)
    big = 4 * OBJ
    model.m.maximize(big * count + model.utility())
    second = _solver(seed, deadline.left())
    status2 = second.solve(model.m)
    solver = second if status2 in (cp_model.OPTIMAL, cp_model.FEASIBLE) else first
    proven1 = status1 == cp_model.OPTIMAL
    info = {
        "count_status": first.status_name(status1),
        "status": second.status_name(status2),
        "max_done": best_count,
        "max_done_proven": proven1,
        "max_done_bound": int(first.best_objective_bound + 1e-6),
        "proven": proven1 and status2 == cp_model.OPTIMAL,
    }
    if proven1 and status2 in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        info["utility_bound"] = (second.best_objective_bound - big * best_count) / OBJ
    return model.routes(solver), info


def _solver(seed: int, limit_s: float) -> cp_model.CpSolver:
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(0.05, limit_s)
    solver.parameters.num_workers = WORKERS
    solver.parameters.random_seed = seed
    return solver


@register("reference")
def reference(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None
) -> Allocation:
    """CP-SAT, lexicographic: most done tasks, then the best utility (see module doc)."""
    routes, info = solve(mission, Deadline(time_limit_s, default_s=30.0), seed)
    return Allocation(Problem(mission).to_assignment(routes), info)
