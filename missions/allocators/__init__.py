"""Allocators, registered by name behind one signature.

An allocator is ``fn(mission, *, seed, time_limit_s) -> Assignment``; the
registry wraps it so every caller gets a scheduled, scored :class:`Plan`::

    plan = allocate(mission, "hungarian", seed=0)

The server, the command line and the benchmark all list methods with
:func:`allocator_names` and run them with :func:`allocate`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from missions.metrics import score
from missions.model import Mission
from missions.plan import Assignment, Plan, schedule


class AllocatorFn(Protocol):
    def __call__(self, mission: Mission, *, seed: int, time_limit_s: float | None) -> Assignment: ...


_REGISTRY: dict[str, AllocatorFn] = {}


def register(name: str) -> Callable[[AllocatorFn], AllocatorFn]:
    """Register the decorated function as the allocator called ``name``."""

    def decorate(fn: AllocatorFn) -> AllocatorFn:
        if name in _REGISTRY:
            raise ValueError(f"allocator {name!r} registered twice")
        _REGISTRY[name] = fn
        return fn

    return decorate


def allocator_names() -> list[str]:
    """Every registered method, in registration order."""
    _load_builtin()
    return list(_REGISTRY)


def allocate(
    mission: Mission, method: str, *, seed: int = 0, time_limit_s: float | None = None
) -> Plan:
    """Run allocator ``method`` on ``mission`` and return the scheduled, scored plan."""
    _load_builtin()
    if method not in _REGISTRY:
        raise KeyError(f"unknown allocator {method!r}; known: {', '.join(_REGISTRY)}")
    missing = [v.id for v in mission.vehicles if v.position is None]
    if missing:
        raise ValueError(f"vehicles {missing} have no start position to plan from")
    started = time.perf_counter()
    assignment = _REGISTRY[method](mission, seed=seed, time_limit_s=time_limit_s)
    wall = time.perf_counter() - started
    plan = schedule(mission, assignment, method)
    plan.wall_time_s = wall
    plan.metrics = score(mission, plan)
    return plan


def _load_builtin() -> None:
    from missions.allocators import hungarian, sequential  # noqa: F401
