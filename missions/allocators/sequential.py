"""``sequential``: tasks in listed order, handed to the vehicles in turn.

The thesis's simplest policy: task k goes to the next vehicle in cyclic order
that can take it (type, remaining range and resources); a task no vehicle can
take stays unassigned, and so does the rest of its target's chain (its order
could not be respected).
"""

from __future__ import annotations

from missions.allocators import register
from missions.allocators.fleet_state import initial_states
from missions.model import Mission
from missions.plan import Assignment


@register("sequential")
def sequential(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None) -> Assignment:
    """Cyclic hand-out in listed order (``seed`` and ``time_limit_s`` are unused)."""
    states = initial_states(mission)
    turn = 0
    assigned: set[int] = set()
    for spec in mission.task_specs():
        if spec.predecessor is not None and spec.predecessor not in assigned:
            continue
        for k in range(len(states)):
            state = states[(turn + k) % len(states)]
            if state.can_take(spec):
                state.take(mission, spec)
                assigned.add(spec.index)
                turn = (turn + k + 1) % len(states)
                break
    return {s.vehicle.id: s.tasks for s in states}
