"""How the learned allocators turn a trained network into a plan (our addition to the paper).

The paper's inference, and our training's greedy figures
(:func:`missions.allocators.dqn.rollout`), give each task to the admissible
vehicle of highest Q-value. That choice sees one task only: a vehicle that
spends its range or resources on an early task can leave a later one (and
its chain) with no vehicle able to do it. This is how the plain rollout
leaves tasks undone that a plan could do: mostly the last targets'
reconnaissance, out of range or resources, with their strike and assessment
behind them. :func:`decode` fixes that at inference, with the same trained
weights, in three deterministic steps (so the plan is the same for any seed):

* **Look-ahead** (:class:`Reach`, :func:`pick`): every admissible vehicle is
  scored by the tasks its taking the current one would *strand*: pending
  tasks that no vehicle could add to its route afterwards (range by the
  cheapest insertion, resources by what is left), with their chain
  successors. Among the vehicles that strand the fewest, the one of highest
  Q-value takes the task; when every choice strands some, the least harmful
  wins. The mask is untouched, so every decision stays feasible.
* **Repair** (:func:`repair`): a task still undone is inserted by the shortest
  ejection chain that works: directly, or after moving up to three tasks of
  vehicles able to do it elsewhere, the whole plan timed exactly each time.
  Tasks placed this way are reported (``Plan.info["repaired"]``).
* **Re-decoding**: while tasks stay undone, the rollout is run again (at most
  :data:`DECODE_PASSES` times) with the tasks earlier passes left undone
  decided first within their chain level, where vehicles still have range
  and resources for them; the best plan (most tasks, then utility) wins.

The network still makes every choice that the look-ahead leaves open.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from missions.allocators.budget import Deadline
from missions.allocators.dqn import QNetwork, inference_mode, q_values
from missions.allocators.insertion import append_rest, candidates
from missions.allocators.mdp import AllocationEnv
from missions.evaluate import Problem, Routes

DECODE_PASSES = 4
"""Most rollouts one plan takes; each after the first puts the tasks left undone first."""
EPS_RANGE_M = 1e-6
"""Range tolerance, as in :meth:`missions.evaluate.Problem.route_ok`."""
EPS_RESOURCE = 1e-9
"""Resource tolerance, as in :meth:`missions.evaluate.Problem.route_ok`."""
EJECT_TOP_K = 3
"""Slots tried for the last task of an ejection chain (the one placed without moving another)."""
EJECT_DEPTH = 3
"""Most tasks one repair moves to make room."""
EJECT_EVALUATIONS = 2000
"""Most exact evaluations one try of an undone task spends."""
REPAIR_EVALUATIONS = 6000
"""Most exact evaluations the repairs of one decoding spend (about 0.3 s at 60 tasks)."""


Decoded = tuple[Routes, dict[int, str], list[int]]
"""Routes, the tasks left undone with their reasons, and the tasks the repair placed."""


def decode(net: QNetwork, problem: Problem, deadline: Deadline | None = None) -> Decoded:
    """The network's plan at inference: look-ahead rollout, repair, re-decoding (see above)."""
    best: tuple[tuple[int, float], Decoded] | None = None
    first: list[int] = []
    budget = Budget()
    for _ in range(DECODE_PASSES):
        result = decode_pass(net, problem, first, deadline, budget)
        e = problem.evaluate(result[0])
        key = e.key if e is not None else (-1, -np.inf)
        if best is None or key > best[0]:
            best = (key, result)
        news = [j for j in sorted(result[1]) if j not in first]
        if not news or (deadline is not None and deadline.timed_out()):
            break
        first += news
    assert best is not None
    return best[1]


def decode_pass(net: QNetwork, problem: Problem, first: list[int],
                deadline: Deadline | None = None, budget: Budget | None = None) -> Decoded:
    """One look-ahead rollout and its repair; tasks in ``first`` lead their chain level.

    One torch thread, as in :func:`missions.allocators.dqn.rollout`. When
    ``deadline`` runs out part-way, the undecided tasks are appended cheaply
    in chain order and nothing is repaired.
    """
    env = AllocationEnv(problem)
    if first:
        rank = {j: r for r, j in enumerate(first)}
        env.order = sorted(env.order, key=lambda j: (problem.specs[j].order,
                                                     rank.get(j, len(rank)), j))
        env.reset()
    reach = Reach(problem)
    reach.refresh(env.routes)
    with inference_mode():
        while not env.done:
            if deadline is not None and deadline.timed_out():
                append_rest(problem, env.routes, env.order[env.cursor:], "utility")
                return env.routes, env.undone, []
            vehicle = pick(q_values(net, env.observe()), choice_losses(env, reach))
            env.step(vehicle)
            reach.refresh(env.routes, [vehicle])
    repaired = repair(problem, env.routes, deadline, budget)
    undone = {j: why for j, why in env.undone.items() if j not in repaired}
    return env.routes, undone, repaired


class Reach:
    """Which vehicle could still add which task to its route (range and resources).

    ``fits[i, k]`` is kept for the routes of an :class:`AllocationEnv` by
    :meth:`refresh` after each decision; :meth:`stranded` asks what one more
    task on one vehicle would change. Timing is left out (an insertion that
    would create a waiting cycle still counts as a fit): the look-ahead is a
    ranking, the mask stays the judge of feasibility.
    """

    def __init__(self, problem: Problem) -> None:
        p = self.p = problem
        self.dist = np.asarray(p.dist, dtype=np.float64)
        names = sorted({r for r in p.resource if r is not None})
        self.res_id = np.array([-1 if r is None else names.index(r) for r in p.resource])
        self.use = np.asarray(p.use, dtype=np.float64)
        self.cap = np.array([[c.get(name, 0.0) for name in names] + [np.inf]
                             for c in p.capacity], dtype=np.float64)
        """Per vehicle the amount carried of each resource; the last column: no resource."""
        self.typed = [np.array([k for k in range(p.n) if p.match[i][k] > 0], dtype=np.int64)
                      for i in range(p.n_vehicles)]
        self.n_res = len(names)
        self.fits = np.zeros((p.n_vehicles, p.n), dtype=bool)

    def refresh(self, routes: Routes, vehicles: range | list[int] | None = None) -> None:
        """Recompute ``fits`` for ``vehicles`` (all by default) from ``routes``."""
        for i in vehicles if vehicles is not None else range(self.p.n_vehicles):
            self.fits[i] = self.row(i, routes[i])

    def row(self, i: int, route: list[int]) -> np.ndarray:
        """Per task whether vehicle ``i`` with ``route`` could still add it."""
        out = np.zeros(self.p.n, dtype=bool)
        tasks = self.typed[i]
        if tasks.size == 0:
            return out
        nodes = np.array([self.p.n + i, *route], dtype=np.int64)
        d = self.dist
        detour = d[nodes[-1], tasks]
        if route:
            a, b = nodes[:-1], nodes[1:]
            mid = d[np.ix_(a, tasks)] + d[np.ix_(b, tasks)] - d[a, b][:, None]
            detour = np.minimum(detour, mid.min(axis=0))
        length = float(d[nodes[:-1], nodes[1:]].sum()) if route else 0.0
        ok = length + detour <= self.p.max_range[i] + EPS_RANGE_M
        ids = np.asarray(route, dtype=np.int64)
        used = np.zeros(self.n_res + 1)
        if route:
            np.add.at(used, self.res_id[ids], self.use[ids])
        used[-1] = 0.0
        left = self.cap[i] - used
        ok &= self.use[tasks] <= left[self.res_id[tasks]] + EPS_RESOURCE
        out[tasks] = ok
        return out

    def stranded(self, pending: np.ndarray, i: int, route: list[int],
                 support: np.ndarray | None = None) -> np.ndarray:
        """The ``pending`` tasks no vehicle could add if vehicle ``i`` had ``route``.

        ``support`` is ``fits.sum(axis=0)``, when the caller has it already.
        """
        support = self.fits.sum(axis=0) if support is None else support
        others = support - self.fits[i]
        return pending & (others == 0) & ~self.row(i, route)


def pending_mask(env: AllocationEnv) -> np.ndarray:
    """Tasks still to decide after the current one whose chain has nothing undone."""
    p = env.p
    alive = np.zeros(p.n, dtype=bool)
    for j in env.order[env.cursor + 1:]:
        pred = p.pred[j]
        alive[j] = pred < 0 or (pred not in env.undone and (pred in env.placed or alive[pred]
                                                            or pred == env.current))
    return alive


def lost_tasks(p: Problem, stranded: np.ndarray, pending: np.ndarray) -> int:
    """How many pending tasks a set of stranded ones takes down (chain successors too)."""
    lost: set[int] = set()
    for k in np.flatnonzero(stranded):
        while k >= 0 and pending[k] and k not in lost:
            lost.add(int(k))
            k = p.succ[k]
    return len(lost)


def choice_losses(env: AllocationEnv, reach: Reach) -> dict[int, int]:
    """Per admissible vehicle, the pending tasks its taking the current task would strand."""
    j, pending = env.current, pending_mask(env)
    support = reach.fits.sum(axis=0)
    out: dict[int, int] = {}
    for i, (pos, _) in env.current_options().items():
        route = env.routes[i]
        route.insert(pos, j)
        try:
            out[i] = lost_tasks(env.p, reach.stranded(pending, i, route, support), pending)
        finally:
            del route[pos]
    return out


def pick(q: np.ndarray, losses: dict[int, int]) -> int:
    """The vehicle of highest Q-value among those that strand the fewest tasks."""
    fewest = min(losses.values())
    return max((i for i, lost in losses.items() if lost == fewest), key=lambda i: (q[i], -i))


@dataclass
class Budget:
    """Exact evaluations the repair may still spend (shared by the passes of one decoding)."""

    left: int = REPAIR_EVALUATIONS


def repair(problem: Problem, routes: Routes, deadline: Deadline | None = None,
           budget: Budget | None = None) -> list[int]:
    """Place undone tasks by ejection chains (in place); returns the tasks placed, in order.

    Chain order is kept: a task is tried only once its predecessor is placed.
    Each task goes in with the shortest chain that works (:func:`ejection_chains`,
    depth 0, 1, ... :data:`EJECT_DEPTH`), the best by exact evaluation; a plan
    that fails :meth:`missions.evaluate.Problem.evaluate` is never kept. At
    most :data:`EJECT_EVALUATIONS` evaluations go to one try of a task and
    ``budget`` (:data:`REPAIR_EVALUATIONS` by default) to all, so the time is
    bounded at any scale, whether or not the undone tasks can be placed.
    """
    budget = budget if budget is not None else Budget()
    placed = {j for r in routes for j in r}
    added: list[int] = []
    progress = True
    while progress:
        progress = False
        for j in range(problem.n):
            if j in placed or (problem.pred[j] >= 0 and problem.pred[j] not in placed):
                continue
            if budget.left <= 0 or (deadline is not None and deadline.timed_out()):
                return added
            better = _best_chain(problem, routes, j, budget, deadline)
            if better is not None:
                routes[:] = better
                placed.add(j)
                added.append(j)
                progress = True
    return added


def _best_chain(problem: Problem, routes: Routes, j: int, budget: Budget,
                deadline: Deadline | None = None) -> Routes | None:
    """The best plan with ``j`` added by the shortest ejection chain that works."""
    target = sum(map(len, routes)) + 1
    allowed = min(EJECT_EVALUATIONS, budget.left)
    for depth in range(EJECT_DEPTH + 1):
        best: tuple[float, Routes] | None = None
        for trial in ejection_chains(problem, routes, j, depth, frozenset(), deadline):
            allowed -= 1
            budget.left -= 1
            e = problem.evaluate(trial)
            if e is not None and e.n_done == target and (best is None or e.utility > best[0]):
                best = (e.utility, trial)
            if allowed <= 0 or (deadline is not None and deadline.timed_out()):
                allowed = 0
                break
        if best is not None:
            return best[1]
        if allowed <= 0:
            return None
    return None


def ejection_chains(problem: Problem, routes: Routes, j: int, depth: int,
                    frozen: frozenset[int], deadline: Deadline | None = None
                    ) -> Iterator[Routes]:
    """Copies of ``routes`` with ``j`` added, moving exactly ``depth`` other tasks.

    Depth 0: ``j`` at one of its :data:`EJECT_TOP_K` cheapest range- and
    resource-feasible slots. Depth ``d``: a task ``k`` leaves a vehicle able to
    do ``j``, ``j`` takes its cheapest slot there, and ``k`` is placed with
    depth ``d - 1`` (tasks already moved in this chain stay where they are).
    Range and resources hold on every route yielded; timing is the caller's.
    Once ``deadline`` has passed nothing more is yielded: between two trials the
    search can try many removals that yield none (hundreds of vehicles).
    """
    if depth == 0:
        for _, v, pos in candidates(problem, routes, j)[:EJECT_TOP_K]:
            trial = [list(r) for r in routes]
            trial[v].insert(pos, j)
            yield trial
        return
    for v in problem.compatible[j]:
        if deadline is not None and deadline.timed_out():
            return
        for k in routes[v]:
            if k in frozen:
                continue
            trial = [list(r) for r in routes]
            trial[v].remove(k)
            slot = next((pos for _, i, pos in candidates(problem, trial, j) if i == v), None)
            if slot is None:
                continue
            trial[v].insert(slot, j)
            yield from ejection_chains(problem, trial, k, depth - 1, frozen | {j}, deadline)
