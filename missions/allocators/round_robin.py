"""``round_robin``: the paper's RR baseline, a fixed cyclic order per task type.

Tasks are handed out chain level by chain level (every target's first task,
then every second task, ...), each to the next vehicle, in a fixed cyclic
order kept separately for each capability, that can take it (type, remaining
range and resources). A task whose predecessor found no vehicle is left out
with it. No distance, time or capability level is considered.
"""

from __future__ import annotations

from missions.allocators import register
from missions.allocators.fleet_state import initial_states
from missions.model import Mission
from missions.plan import Assignment


@register("round_robin")
def round_robin(
    mission: Mission, *, seed: int = 0, time_limit_s: float | None = None
) -> Assignment:
    """Cyclic type-matched hand-out (``seed`` and ``time_limit_s`` are unused)."""
    states = initial_states(mission)
    turn: dict[str, int] = {}
    placed: set[int] = set()
    specs = sorted(mission.task_specs(), key=lambda s: (s.order, s.index))
    for spec in specs:
        if spec.predecessor is not None and spec.predecessor not in placed:
            continue
        need = spec.task.needs
        able = [s for s in states if s.vehicle.level(need) > 0]
        start = turn.get(need, 0)
        for k in range(len(able)):
            state = able[(start + k) % len(able)]
            if state.can_take(spec):
                state.take(mission, spec)
                placed.add(spec.index)
                turn[need] = (start + k + 1) % len(able)
                break
    return {s.vehicle.id: s.tasks for s in states}
