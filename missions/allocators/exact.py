"""The exact allocation model: CP-SAT, solved lexicographically (imports no heuristic).

The ``reference`` allocator (the benchmark's yardstick) and ``lns``'s exact
polish both use it; it takes an optional hint but never computes one, so no
heuristic module and this one import each other.

The model, per vehicle one circuit (``AddCircuit``) over its start node and
the tasks it could do alone (type, a resource it carries enough of, and in
reach of its range); a skipped task is a self-loop, the arc back to the start
is free (no return leg). Arcs that no feasible route can use are left out:
from a task to its own chain ancestor (the ancestor must end first), and
arcs that cannot be reached within the vehicle's range. Integer start-time
variables follow every chosen arc (start >= previous end + flight time) and
every chain link (start >= predecessor's end); a task is done only if its
predecessor is. Range and resource use are knapsacks per vehicle.

Redundant constraints tighten the relaxation: each start is at least the
earliest any compatible vehicle could arrive (chain links included); each
vehicle's finish time is at least its total flight time plus its total
service time (linear in the arc literals, the link the LP needs between
routes and the time objective). Vehicles identical in everything (roles,
levels, resources, speed, range, start) are ordered: the later one is used
only if the earlier is, and takes a first task of higher index.

Units and exactness: distances and times are integers in cm and ms
(:data:`SCALE`, :data:`TIME_SCALE`). Flight times and services are rounded *down* and the
objective's cost terms rounded down (the matching reward up), so the model's
``U`` is never below a plan's true ``U``: ``utility_bound`` is a valid upper
bound, and a proven optimum is optimal to within the rounding (~1e-6 in U).
Range knapsacks use distances rounded *up*, so every model solution is
feasible. Returned routes are always re-timed and scored by
:mod:`missions.evaluate`.

Solved in two phases within the time limit. A hint, when given, starts both
phases with a complete, feasible assignment of every variable. Phase 1 maximises the number of done
tasks; it is skipped when the hint already does every task (the maximum is
then trivially proven). Phase 2 fixes that number and maximises ``U``. A
model too large to build within the budget is not solved (``status``
``NOT_BUILT``): its size grows with the square of the tasks each vehicle can
reach (about 400 000 arcs at 200 vehicles and 600 tasks).
``Plan.info`` reports each phase's status, the proven maximum of done tasks
and the bound on ``U`` (``utility_bound``; equal to the plan's ``U`` up to
rounding when ``proven``).
"""

from __future__ import annotations

import math

from ortools.sat.python import cp_model

from missions.allocators.budget import Deadline
from missions.evaluate import Problem, Routes
from missions.model import Mission

SCALE = 100
"""Centimetres per metre in the model's range knapsacks."""
TIME_SCALE = 1000
"""Milliseconds per second in the model's times."""
OBJ = 10**12
"""Objective units per unit of ``U``."""
WORKERS = 2
"""CP-SAT workers: the benchmark machine has two cores."""


class OutOfTime(Exception):
    """The model could not be built within the budget (very large instances)."""


def reachable_tasks(p: Problem) -> list[list[int]]:
    """Per vehicle the tasks it could do alone and reach from its start."""
    out: list[list[int]] = [[] for _ in range(p.n_vehicles)]
    for j, takers in enumerate(p.compatible):
        for i in takers:
            if p.dist[p.n + i][j] <= p.max_range[i] + 1e-6:
                out[i].append(j)
    return out


def arc_count(problem: Problem) -> int:
    """How many arc literals the model would have at most (its size, before building it)."""
    return sum((len(tasks) + 1) ** 2 for tasks in reachable_tasks(problem))


class Model:
    """The CP-SAT model of one mission (see the module docstring)."""

    def __init__(self, problem: Problem, deadline: Deadline | None = None) -> None:
        self.p, self.m = problem, cp_model.CpModel()
        self.deadline = deadline
        p = problem
        self.arcs: list[dict[tuple[int, int], cp_model.IntVar]] = []
        self.does: list[list[cp_model.BoolVarT | None]] = [[None] * p.n
                                                           for _ in range(p.n_vehicles)]
        """Per vehicle and task the literal "vehicle i does task j" (None: it cannot)."""
        self.idle: list[cp_model.IntVar] = []
        self.service_int = [math.floor(TIME_SCALE * s) for s in p.service]
        self.tasks = reachable_tasks(p)
        self.earliest = self._earliest()
        horizon = int(TIME_SCALE * (sum(p.service) + sum(
            r / s for r, s in zip(p.max_range, p.speed, strict=True)))) + 1
        self.start = [self.m.new_int_var(min(self.earliest[j], horizon), horizon, f"s{j}")
                      for j in range(p.n)]
        self.finish = [self.m.new_int_var(0, horizon, f"f{i}") for i in range(p.n_vehicles)]
        self.done = [self.m.new_bool_var(f"d{j}") for j in range(p.n)]
        for i in range(p.n_vehicles):
            self._vehicle(i)
        self._check_time()
        for j in range(p.n):
            takers = [lit for d in self.does if (lit := d[j]) is not None]
            self.m.add(sum(takers) == self.done[j])
            if p.pred[j] >= 0:
                pred = p.pred[j]
                self.m.add_implication(self.done[j], self.done[pred])
                self.m.add(self.start[j] >= self.start[pred] + self.service_int[pred]
                           ).only_enforce_if(self.done[j])
        self._break_symmetry()

    def fly(self, i: int, a: int, b: int) -> int:
        """Flight time of vehicle ``i`` from node ``a`` to task ``b`` [ms, rounded down]."""
        return math.floor(TIME_SCALE * self.p.dist[a][b] / self.p.speed[i])

    def _check_time(self) -> None:
        if self.deadline is not None and self.deadline.timed_out():
            raise OutOfTime(f"the exact model of {self.p.n} tasks and {self.p.n_vehicles} "
                            f"vehicles was not built within its budget")

    def _earliest(self) -> list[int]:
        """Earliest possible start of each task [ms]: first flight, then chain links."""
        p, est = self.p, [0] * self.p.n
        members = [set(tasks) for tasks in self.tasks]
        for j in range(p.n):  # specs are in chain order within a target
            takers = [self.fly(i, p.n + i, j) for i in range(p.n_vehicles) if j in members[i]]
            est[j] = min(takers, default=0)
            if p.pred[j] >= 0:
                est[j] = max(est[j], est[p.pred[j]] + self.service_int[p.pred[j]])
        return est

    def _ancestors(self, j: int) -> set[int]:
        out, k = set(), self.p.pred[j]
        while k >= 0:
            out.add(k)
            k = self.p.pred[k]
        return out

    def _vehicle(self, i: int) -> None:
        p, m = self.p, self.m
        tasks = self.tasks[i]
        depot = p.n + i
        nodes = {depot: 0, **{j: k + 1 for k, j in enumerate(tasks)}}
        arcs: dict[tuple[int, int], cp_model.IntVar] = {}
        idle = m.new_bool_var(f"idle{i}")
        self.idle.append(idle)
        circuit: list[cp_model.ArcT] = [(0, 0, idle)]
        does: dict[int, cp_model.BoolVarT] = {}
        for j in tasks:
            skip = m.new_bool_var(f"skip{i}_{j}")
            does[j] = self.does[i][j] = ~skip
            circuit.append((nodes[j], nodes[j], skip))
        reach = p.max_range[i] + 1e-6
        for a in [depot, *tasks]:
            self._check_time()
            ancestors = self._ancestors(a) if a < p.n else set()
            for b in [*tasks, depot]:
                if a == b or b in ancestors:
                    continue
                if b != depot and p.dist[depot][a] + p.dist[a][b] > reach:
                    continue
                lit = m.new_bool_var(f"x{i}_{a}_{b}")
                arcs[a, b] = lit
                circuit.append((nodes[a], nodes[b], lit))
                if b != depot:
                    ready = 0 if a == depot else self.start[a] + self.service_int[a]
                    m.add(self.start[b] >= ready + self.fly(i, a, b)).only_enforce_if(lit)
                elif a != depot:
                    m.add(self.finish[i] >= self.start[a] + self.service_int[a]
                          ).only_enforce_if(lit)
        m.add_circuit(circuit)
        length = sum(math.ceil(SCALE * p.dist[a][b]) * lit for (a, b), lit in arcs.items()
                     if b != depot)
        m.add(length <= int(SCALE * p.max_range[i]))
        work: cp_model.LinearExpr | int = sum(
            self.fly(i, a, b) * lit for (a, b), lit in arcs.items() if b != depot)
        work += sum(self.service_int[j] * does[j] for j in tasks)
        m.add(self.finish[i] >= work)
        for name, amount in p.capacity[i].items():
            use = [round(1000 * p.use[j]) * does[j] for j in tasks
                   if p.resource[j] == name]
            if use:
                m.add(sum(use) <= math.floor(1000 * amount + 1e-6))
        self.arcs.append(arcs)

    def _break_symmetry(self) -> None:
        """Order vehicles that are identical in every respect (see the module docstring)."""
        vehicles = self.p.mission.vehicles
        signature = [v.model_dump(exclude={"id"}) for v in vehicles]
        for k in range(1, len(vehicles)):
            earlier = [i for i in range(k) if signature[i] == signature[k]]
            if not earlier:
                continue
            i = earlier[-1]
            self.m.add_implication(self.idle[i], self.idle[k])
            first = {i_: sum(j * lit for (a, j), lit in self.arcs[i_].items()
                             if a == self.p.n + i_ and j < self.p.n) for i_ in (i, k)}
            self.m.add(first[i] <= first[k]).only_enforce_if(~self.idle[k])

    def utility(self) -> cp_model.LinearExprT:
        """``OBJ * U`` as an integer expression, never below the true ``U``."""
        p = self.p
        terms = [math.ceil(OBJ * p.w_match * p.match[i][j]) * does
                 for i in range(p.n_vehicles) for j in range(p.n)
                 if (does := self.does[i][j]) is not None]
        terms += [-math.floor(OBJ * p.w_dist * p.dist[a][b]) * lit
                  for arcs in self.arcs for (a, b), lit in arcs.items() if b < p.n]
        terms += [-math.floor(OBJ * p.w_time / TIME_SCALE) * f for f in self.finish]
        return sum(terms)

    def hint(self, routes: Routes) -> None:
        """Suggest ``routes`` (feasible) to the solver: every variable gets a value."""
        m, p = self.m, self.p
        m.clear_hints()
        placed = {j for r in routes for j in r}
        for i, arcs in enumerate(self.arcs):
            chosen = set(zip([p.n + i, *routes[i]], [*routes[i], p.n + i], strict=True))
            for key, lit in arcs.items():
                m.add_hint(lit, key in chosen)
            m.add_hint(self.idle[i], not routes[i])
            for j in self.tasks[i]:
                does = self.does[i][j]
                assert does is not None  # set for every task in the vehicle's reach
                m.add_hint(does, j in routes[i])
        for j in range(p.n):
            m.add_hint(self.done[j], j in placed)
        starts, finish = self._integer_schedule(routes)
        for j in range(p.n):
            m.add_hint(self.start[j], starts.get(j, self.earliest[j]))
        for i in range(p.n_vehicles):
            m.add_hint(self.finish[i], finish[i])

    def _integer_schedule(self, routes: Routes) -> tuple[dict[int, int], list[int]]:
        """Earliest start times [ms] of ``routes`` in the model's integer units."""
        p, starts = self.p, {}
        ends: dict[int, int] = {}
        cursor, clock = [0] * len(routes), [0] * len(routes)
        here = [p.n + i for i in range(len(routes))]
        progressed = True
        while progressed:
            progressed = False
            for i, route in enumerate(routes):
                while cursor[i] < len(route):
                    j = route[cursor[i]]
                    if p.pred[j] >= 0 and p.pred[j] not in ends:
                        break
                    start = max(clock[i] + self.fly(i, here[i], j), self.earliest[j],
                                ends.get(p.pred[j], 0))
                    starts[j], ends[j] = start, start + self.service_int[j]
                    clock[i], here[i] = ends[j], j
                    cursor[i] += 1
                    progressed = True
        return starts, clock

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
    mission: Mission, deadline: Deadline, seed: int = 0, hint: Routes | None = None,
    problem: Problem | None = None, work: float | None = None,
) -> tuple[Routes, dict[str, float | int | str | bool]]:
    """Lexicographic solve within ``deadline``; the routes and what the solver proved.

    ``hint`` must be feasible (as every plan of :mod:`missions.evaluate` is).
    ``work`` is a budget of CP-SAT's deterministic time [its own units, about
    seconds]: with it the solver runs on one worker and stops on that budget
    (40% for phase 1), so the same seed gives the same answer on any machine
    while the wall-clock ``deadline`` has not run out first. A model too large
    to build within ``deadline`` is not solved: the hint (or no route) comes
    back with ``status`` ``NOT_BUILT``.
    """
    problem = problem if problem is not None else Problem(mission)
    if hint is not None and problem.evaluate(hint) is None:
        hint = None  # infeasible: neither hinted nor returned
    fallback = ([list(r) for r in hint] if hint is not None
                else [[] for _ in range(problem.n_vehicles)])
    try:
        model = Model(problem, deadline)
        if hint is not None:
            model.hint(hint)
    except OutOfTime:
        return fallback, {"status": "NOT_BUILT", "count_status": "NOT_BUILT",
                          "solve_s": round(deadline.elapsed(), 3)}
    count = sum(model.done)
    n_hint = sum(map(len, hint)) if hint is not None else -1
    info: dict[str, float | int | str | bool] = {}
    used = 0.0
    if n_hint == problem.n:
        status1, best_count, bound1, phase1 = cp_model.OPTIMAL, problem.n, problem.n, None
        info["count_status"] = "HINT_COMPLETE"
    else:
        model.m.maximize(count)
        phase1 = _solver(seed, 0.4 * deadline.left(), None if work is None else 0.4 * work)
        status1 = phase1.solve(model.m)
        used = phase1.deterministic_time
        info["count_status"] = phase1.status_name(status1)
        if status1 not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
            return fallback, {**info, "status": "NONE"}
        best_count = round(phase1.objective_value)
        bound1 = int(phase1.best_objective_bound + 1e-6)
        model.hint(model.routes(phase1))
    if best_count == problem.n:
        for d in model.done:
            model.m.add(d == 1)
    else:
        model.m.add(count == best_count)
    model.m.maximize(model.utility())
    second = _solver(seed, deadline.left(), None if work is None else max(0.0, work - used))
    status2 = second.solve(model.m)
    found = status2 in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    proven1 = status1 == cp_model.OPTIMAL
    info.update({
        "status": second.status_name(status2),
        "max_done": best_count,
        "max_done_proven": proven1,
        "max_done_bound": bound1,
        "proven": proven1 and status2 == cp_model.OPTIMAL,
        "solve_s": round(deadline.elapsed(), 3),
    })
    if proven1 and found:
        info["utility_bound"] = second.best_objective_bound / OBJ
    if found:
        return model.routes(second), info
    if phase1 is not None:
        return model.routes(phase1), info
    return fallback, info


def _solver(seed: int, limit_s: float, work: float | None = None) -> cp_model.CpSolver:
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(0.05, limit_s) if math.isfinite(limit_s) else 1e9
    solver.parameters.random_seed = seed
    if work is None:
        solver.parameters.num_workers = WORKERS
    else:
        solver.parameters.num_workers = 1
        solver.parameters.max_deterministic_time = max(1e-3, work)
    return solver
