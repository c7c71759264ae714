"""A fast, exact evaluator of candidate solutions for the search-based allocators.

Optimisers try thousands of candidates; building pydantic plans for each would
dominate their time. :class:`Problem` compiles a mission into plain lists
(tasks and vehicles by index) once, and :meth:`Problem.evaluate` times a
candidate -- per vehicle an ordered list of task indices -- with the same
rules as :func:`missions.plan.schedule` and scores it with the same formula as
:mod:`missions.metrics`. A candidate is *feasible* when every task in it
would count as done: type, range and resources hold on every route, each
task's chain predecessor is in the candidate, and there is no precedence
cycle. Optimisers keep only feasible candidates, so every plan they return
passes the checker.
"""

from __future__ import annotations

from dataclasses import dataclass

from missions.metrics import WEIGHTS, Weights, range_scale_m, time_scale_s
from missions.model import Mission, distance
from missions.plan import Assignment

Routes = list[list[int]]
"""Per vehicle (by index in ``mission.vehicles``) the ordered task indices."""


@dataclass(frozen=True)
class Evaluation:
    """The objectives of one feasible candidate (raw units as in metrics)."""

    n_done: int
    distance_m: float
    total_time_s: float
    makespan_s: float
    matching: float
    utility: float

    @property
    def key(self) -> tuple[int, float]:
        """Lexicographic rank: more done tasks first, then higher utility."""
        return (self.n_done, self.utility)


class Problem:
    """A mission compiled for fast evaluation (see the module docstring)."""

    def __init__(self, mission: Mission, weights: Weights = WEIGHTS) -> None:
        self.mission = mission
        self.specs = mission.task_specs()
        self.n, self.n_vehicles = len(self.specs), len(mission.vehicles)
        points = [s.position for s in self.specs]
        points += [v.position or (0.0, 0.0, 0.0) for v in mission.vehicles]
        self.dist = [[distance(a, b) for b in points] for a in points]
        """Distance [m] between nodes: tasks 0..n-1, then vehicle starts n..n+V-1."""
        self.pred = [-1 if s.predecessor is None else s.predecessor for s in self.specs]
        self.succ = [-1] * self.n
        """Chain successor of each task (-1: last of its chain)."""
        for j, p in enumerate(self.pred):
            if p >= 0:
                self.succ[p] = j
        self.service = [mission.service_s(s.task) for s in self.specs]
        self.speed = [v.cruise_speed_mps for v in mission.vehicles]
        self.max_range = [v.max_range_m for v in mission.vehicles]
        self.match = [[min(1.0, v.level(s.task.needs) / s.task.demand) for s in self.specs]
                      for v in mission.vehicles]
        """Matching degree of vehicle i on task j (0 = cannot do it)."""
        self.resource = [s.task.resource for s in self.specs]
        self.use = [s.task.resource_use if s.task.resource else 0.0 for s in self.specs]
        self.capacity = [dict(v.resources) for v in mission.vehicles]
        self.compatible = [[i for i in range(self.n_vehicles) if self._can(i, j)]
                           for j in range(self.n)]
        """Per task the vehicles that could do it alone (type and resource)."""
        kinds = [frozenset(c for c, level in v.capabilities.items() if level > 0)
                 for v in mission.vehicles]
        self.peers = [[k for k in range(self.n_vehicles) if k != i and kinds[k] == kinds[i]]
                      for i in range(self.n_vehicles)]
        """Per vehicle the other vehicles with the same capabilities."""
        self.weights = weights
        self.w_dist = weights.alpha / range_scale_m(mission)
        self.w_time = weights.beta / time_scale_s(mission)
        self.w_match = weights.gamma / self.n
        self._routes: dict[tuple[int, ...], tuple[bool, float, float]] = {}
        """Per (vehicle, *route): feasible alone, length, matching (a bounded cache)."""

    def _can(self, i: int, j: int) -> bool:
        if self.match[i][j] <= 0:
            return False
        name = self.resource[j]
        return name is None or self.use[j] <= self.capacity[i].get(name, 0.0) + 1e-9

    def route_ok(self, i: int, route: list[int]) -> bool:
        """Type, range and resources of one vehicle's route (no timing)."""
        used: dict[str, float] = {}
        here, length = self.n + i, 0.0
        for j in route:
            if self.match[i][j] <= 0:
                return False
            length += self.dist[here][j]
            here = j
            name = self.resource[j]
            if name is not None:
                used[name] = used.get(name, 0.0) + self.use[j]
                if used[name] > self.capacity[i].get(name, 0.0) + 1e-9:
                    return False
        return length <= self.max_range[i] + 1e-6

    def route_length(self, i: int, route: list[int]) -> float:
        """Route length of vehicle ``i`` [m]."""
        here, length = self.n + i, 0.0
        for j in route:
            length += self.dist[here][j]
            here = j
        return length

    def _route(self, i: int, route: list[int]) -> tuple[bool, float, float]:
        key = (i, *route)
        hit = self._routes.get(key)
        if hit is None:
            if len(self._routes) > 200_000:
                self._routes.clear()
            row = self.match[i]
            hit = self._routes[key] = (self.route_ok(i, route), self.route_length(i, route),
                                       sum(row[j] for j in route))
        return hit

    def evaluate(self, routes: Routes) -> Evaluation | None:
        """Objectives of ``routes``, or ``None`` when it is not feasible."""
        dist = matching = 0.0
        for i, r in enumerate(routes):
            ok, length, match = self._route(i, r)
            if not ok:
                return None
            dist += length
            matching += match
        ends = self.end_times(routes)
        if ends is None:
            return None
        finish = [ends[r[-1]] if r else 0.0 for r in routes]
        total = sum(finish)
        utility = self.w_match * matching - self.w_dist * dist - self.w_time * total
        return Evaluation(sum(map(len, routes)), dist, total, max(finish, default=0.0),
                          matching / self.n, utility)

    def end_times(self, routes: Routes) -> list[float] | None:
        """End time [s] of every task in ``routes`` (``None``: cycle or missing predecessor)."""
        n, pred, dist, service = self.n, self.pred, self.dist, self.service
        ends = [-1.0] * n
        cursor = [0] * len(routes)
        clock = [0.0] * len(routes)
        here = [n + i for i in range(len(routes))]
        pending = [i for i, r in enumerate(routes) if r]
        while pending:
            waiting, progressed = [], False
            for i in pending:
                route, k, size = routes[i], cursor[i], len(routes[i])
                t, at, speed = clock[i], here[i], self.speed[i]
                while k < size:
                    j = route[k]
                    p = pred[j]
                    if p >= 0 and ends[p] < 0:
                        break
                    t += dist[at][j] / speed
                    if p >= 0 and ends[p] > t:
                        t = ends[p]
                    t += service[j]
                    ends[j] = t
                    at = j
                    k += 1
                progressed = progressed or k > cursor[i]
                if k < size:
                    waiting.append(i)
                cursor[i], clock[i], here[i] = k, t, at
            if not progressed:
                return None  # a precedence cycle, or a predecessor nobody does
            pending = waiting
        return ends

    def to_assignment(self, routes: Routes) -> Assignment:
        """The routes as task ids per vehicle id."""
        return {v.id: [self.specs[j].id for j in routes[i]]
                for i, v in enumerate(self.mission.vehicles)}

    def from_assignment(self, assignment: Assignment) -> Routes:
        """Routes (task indices per vehicle index) from an assignment."""
        index = {s.id: s.index for s in self.specs}
        return [[index[t] for t in assignment.get(v.id, [])] for v in self.mission.vehicles]

    def score(self, evaluation: Evaluation) -> float:
        """The positive form ``U + alpha + beta`` in [0, 1] that gaps are measured on."""
        return evaluation.utility + self.weights.alpha + self.weights.beta
