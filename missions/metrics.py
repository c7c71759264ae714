"""One scoring function for every plan, so every allocator is judged by the same code.

Reported raw:

* ``matching_degree``: mean over *all* tasks of ``min(1, level / demand)``,
  undone tasks scoring 0 (so dropping hard tasks cannot raise it);
  ``matching_degree_done``: the same mean over done tasks only;
* ``total_distance_m``: sum of route lengths (no return leg);
* ``makespan_s``: latest finish time; ``total_time_s``: sum of vehicles' finish
  times, precedence waits included (vehicles without tasks finish at 0);
* ``completion_rate``: share of tasks done (see :mod:`missions.checker`);
* ``constraints_ok``: no hard constraint is broken (leaving a task unassigned
  is not one, see the checker); ``all_assigned``: every task is in the plan;
* ``wall_time_s``: how long the allocator ran.

Normalised, and the combined utility every optimiser maximises (the paper's
``U = -(alpha L + beta T) + gamma M``, whose scales it leaves open):

* ``M`` = ``matching_degree`` (already in [0, 1]);
* ``L`` = ``range_norm`` = total distance / the fleet's range budget
  (sum of ``max_range_m``), in [0, 1] for any plan within range;
* ``T`` = ``time_norm`` = total time / the fleet's time budget (sum over
  vehicles of ``max_range_m / cruise_speed_mps``, plus the service time of
  every task); below 1 for any plan without long precedence waits;
* weights ``alpha = beta = 0.25``, ``gamma = 0.5`` (:data:`WEIGHTS`).

Both scales depend on the mission only, so ``U`` is linear in the plan's
distance, total time and matching; exact solvers use the same formula. Plans
are ranked lexicographically everywhere: first the number of done tasks, then
``U``.
"""

from __future__ import annotations

from dataclasses import dataclass

from missions.checker import UNASSIGNED, check
from missions.model import Mission
from missions.plan import Plan


@dataclass(frozen=True)
class Weights:
    """Weights of the combined utility; they sum to 1."""

    alpha: float = 0.25
    """Weight of the normalised total range."""
    beta: float = 0.25
    """Weight of the normalised total time."""
    gamma: float = 0.5
    """Weight of the matching degree."""


WEIGHTS = Weights()


def range_scale_m(mission: Mission) -> float:
    """The fleet's range budget, the unit of ``L`` [m]."""
    return sum(v.max_range_m for v in mission.vehicles)


def time_scale_s(mission: Mission) -> float:
    """The fleet's time budget, the unit of ``T`` [s]."""
    flying = sum(v.max_range_m / v.cruise_speed_mps for v in mission.vehicles)
    return flying + sum(mission.service_s(s.task) for s in mission.task_specs())


def utility(
    mission: Mission, matching: float, distance_m: float, total_time_s: float,
    weights: Weights = WEIGHTS,
) -> float:
    """The combined utility ``U`` from raw objectives (see the module docstring)."""
    range_norm = distance_m / range_scale_m(mission)
    time_norm = total_time_s / time_scale_s(mission)
    return -(weights.alpha * range_norm + weights.beta * time_norm) + weights.gamma * matching


def score(mission: Mission, plan: Plan) -> dict[str, float | bool]:
    """The metrics of ``plan`` for ``mission`` (see the module docstring)."""
    violations, done = check(mission, plan)
    specs = mission.task_specs()
    owner = {t.task_id: r.vehicle_id for r in plan.routes for t in r.tasks}
    matching = [
        min(1.0, mission.vehicle(owner[s.id]).level(s.task.needs) / s.task.demand)
        if s.id in done else 0.0
        for s in specs
    ]
    n_done = len(done)
    hard = [v for v in violations if v.constraint != UNASSIGNED]
    distance_m = sum(r.distance_m for r in plan.routes)
    total_time_s = sum(r.finish_s for r in plan.routes)
    matching_degree = sum(matching) / len(specs)
    return {
        "tasks_total": float(len(specs)),
        "tasks_done": float(n_done),
        "completion_rate": n_done / len(specs),
        "matching_degree": matching_degree,
        "matching_degree_done": sum(matching) / n_done if n_done else 0.0,
        "total_distance_m": distance_m,
        "makespan_s": max((r.finish_s for r in plan.routes), default=0.0),
        "total_time_s": total_time_s,
        "range_norm": distance_m / range_scale_m(mission),
        "time_norm": total_time_s / time_scale_s(mission),
        "utility": utility(mission, matching_degree, distance_m, total_time_s),
        "violations": float(len(hard)),
        "unassigned": float(len(violations) - len(hard)),
        "constraints_ok": not hard,
        "all_assigned": len(hard) == len(violations),
        "wall_time_s": plan.wall_time_s,
    }
