"""Random-key decoding shared by the population methods (``ga``, ``pso``, ``mopso``).

A candidate is a vector of ``2 n`` numbers in [0, 1) for ``n`` tasks:

* the first ``n`` keys order the tasks *operation-based* (as in job-shop
  genetic algorithms): sorting them gives a sequence of targets, and the k-th
  time a target appears it stands for the k-th task of its chain, so every
  vector decodes to a chain-respecting dispatch order;
* key ``n + j`` picks the vehicle of task ``j`` among the vehicles that can do
  it: ``floor(key * count)``.

Tasks are appended to their vehicle's route in dispatch order. With
``repair`` on, a task that does not fit its vehicle (range, resources) goes to
the next compatible vehicle that it fits; otherwise, or when none fits, it is
dropped and so are its chain successors. Appending in a chain-respecting order
never creates a precedence cycle, so every decoded candidate is feasible.
"""

from __future__ import annotations

from collections.abc import Sequence

from missions.evaluate import Problem, Routes


class _Fleet:
    """Routes under construction with their length and resource use."""

    def __init__(self, problem: Problem) -> None:
        self.p = problem
        self.routes: Routes = [[] for _ in range(problem.n_vehicles)]
        self.length = [0.0] * problem.n_vehicles
        self.used: list[dict[str, float]] = [{} for _ in range(problem.n_vehicles)]
        self.placed = [False] * problem.n

    def fits(self, i: int, j: int) -> bool:
        p = self.p
        here = self.routes[i][-1] if self.routes[i] else p.n + i
        if self.length[i] + p.dist[here][j] > p.max_range[i] + 1e-6:
            return False
        name = p.resource[j]
        if name is None:
            return True
        return self.used[i].get(name, 0.0) + p.use[j] <= p.capacity[i].get(name, 0.0) + 1e-9

    def append(self, i: int, j: int) -> None:
        p = self.p
        here = self.routes[i][-1] if self.routes[i] else p.n + i
        self.length[i] += p.dist[here][j]
        name = p.resource[j]
        if name is not None:
            self.used[i][name] = self.used[i].get(name, 0.0) + p.use[j]
        self.routes[i].append(j)
        self.placed[j] = True


def chain_order(problem: Problem, keys: Sequence[float]) -> list[int]:
    """Operation-based dispatch order of all tasks from the first ``n`` keys."""
    firsts = [s.index - s.order for s in problem.specs]
    taken: dict[int, int] = {}
    order = []
    for j in sorted(range(problem.n), key=lambda k: keys[k]):
        head = firsts[j]
        order.append(head + taken.get(head, 0))
        taken[head] = taken.get(head, 0) + 1
    return order


def decode(problem: Problem, keys: Sequence[float], repair: bool = True) -> Routes:
    """Feasible routes from a ``2 n`` random-key vector (see the module docstring)."""
    fleet = _Fleet(problem)
    for j in chain_order(problem, keys):
        options = problem.compatible[j]
        pred = problem.pred[j]
        if not options or (pred >= 0 and not fleet.placed[pred]):
            continue
        first = min(int(keys[problem.n + j] * len(options)), len(options) - 1)
        tries = options[first:] + options[:first] if repair else [options[first]]
        for i in tries:
            if fleet.fits(i, j):
                fleet.append(i, j)
                break
    return fleet.routes
