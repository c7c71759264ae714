"""One scoring function for every plan, so every allocator is judged by the same code.

Reported (raw):

* ``matching_degree``: mean over *all* tasks of ``min(1, level / demand)``,
  undone tasks scoring 0 (so dropping hard tasks cannot raise it);
  ``matching_degree_done``: the same mean over done tasks only;
* ``total_distance_m``: sum of route lengths;
* ``makespan_s``: latest finish time; ``total_time_s``: sum of vehicles' finish
  times, precedence waits included;
* ``completion_rate``: share of tasks done (see :mod:`missions.checker`);
* ``constraints_ok``: no hard constraint is violated and every task is assigned;
* ``wall_time_s``: how long the allocator ran.
"""

from __future__ import annotations

from missions.checker import check
from missions.model import Mission
from missions.plan import Plan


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
    return {
        "tasks_total": float(len(specs)),
        "tasks_done": float(n_done),
        "completion_rate": n_done / len(specs),
        "matching_degree": sum(matching) / len(specs),
        "matching_degree_done": sum(matching) / n_done if n_done else 0.0,
        "total_distance_m": sum(r.distance_m for r in plan.routes),
        "makespan_s": max((r.finish_s for r in plan.routes), default=0.0),
        "total_time_s": sum(r.finish_s for r in plan.routes),
        "violations": float(len(violations)),
        "constraints_ok": not violations,
        "wall_time_s": plan.wall_time_s,
    }
