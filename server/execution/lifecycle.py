"""A mission's life cycle: its states, and which changes of state are legal.

::

    created -> planned -> running <-> paused -> completed | aborted | failed | interrupted
                                        interrupted -> running (resume) | aborted

``interrupted`` is what a mission in the air becomes when the server stops or
dies under it; it is not final: it can be resumed or aborted. ``completed``,
``aborted`` and ``failed`` are final.
"""

from __future__ import annotations

from enum import StrEnum


class MissionState(StrEnum):
    """Where a mission is in its life (stored and served as the lower-case name)."""

    CREATED = "created"
    PLANNED = "planned"
    RUNNING = "running"
    PAUSED = "paused"
    COMPLETED = "completed"
    ABORTED = "aborted"
    FAILED = "failed"
    INTERRUPTED = "interrupted"


S = MissionState
TRANSITIONS: dict[MissionState, frozenset[MissionState]] = {
    S.CREATED: frozenset({S.PLANNED, S.FAILED}),
    S.PLANNED: frozenset({S.RUNNING, S.ABORTED, S.FAILED, S.INTERRUPTED}),
    S.RUNNING: frozenset({S.PAUSED, S.COMPLETED, S.ABORTED, S.FAILED, S.INTERRUPTED}),
    S.PAUSED: frozenset({S.RUNNING, S.ABORTED, S.FAILED, S.INTERRUPTED}),
    S.INTERRUPTED: frozenset({S.RUNNING, S.ABORTED}),
    S.COMPLETED: frozenset(),
    S.ABORTED: frozenset(),
    S.FAILED: frozenset(),
}
FINAL = frozenset(s for s, nexts in TRANSITIONS.items() if not nexts)
ACTIVE = frozenset({S.PLANNED, S.RUNNING, S.PAUSED})
"""States in which a mission holds its vehicles (no other mission may take them)."""


class IllegalTransition(Exception):
    """A change of state the life cycle does not allow (answered 409, naming ``current``)."""

    def __init__(self, current: MissionState, wanted: MissionState) -> None:
        super().__init__(f"mission is {current.value}; it cannot become {wanted.value}")
        self.current = current
        self.wanted = wanted


def check(current: MissionState, wanted: MissionState) -> None:
    """Raise :class:`IllegalTransition` unless ``current -> wanted`` is legal."""
    if wanted not in TRANSITIONS[current]:
        raise IllegalTransition(current, wanted)
