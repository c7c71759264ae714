"""Allocators, registered by name behind one signature.

An allocator is ``fn(mission, *, seed, time_limit_s) -> Assignment`` (or an
:class:`Allocation`, an assignment plus what the method reports about itself,
such as an exact solver's bound); the registry wraps it so every caller gets a
scheduled, scored :class:`Plan`::

    plan = allocate(mission, "hungarian", seed=0)

``time_limit_s`` is a wall-clock budget [s] (``None``: the method's default);
methods that search stop when it is spent and return their best plan so far,
at any scale (the clock starts before the mission is compiled). Search
methods, the exact ``reference`` and the OR-tools ones also take
``iterations``, a budget of iterations with which the same seed gives the same
plan on any machine (see :mod:`missions.allocators.budget`); asking it of a
method without one is an error. ``options`` passes what only some methods
take (``reference``'s ``hint``). The server, the command line and the
benchmark all list methods with :func:`allocator_names` and run them with
:func:`allocate`. Every plan says which tasks it leaves undone and why
(``Plan.undone``, :mod:`missions.undone`).
"""

from __future__ import annotations

import inspect
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from missions.allocators.budget import check_limits
from missions.metrics import score
from missions.model import Mission
from missions.plan import Assignment, Plan, schedule
from missions.undone import undone_reasons

log = logging.getLogger(__name__)


@dataclass
class Allocation:
    """An assignment plus what the allocator reports (copied into ``Plan.info``)."""

    assignment: Assignment
    info: dict[str, float | int | str | bool] = field(default_factory=dict)


class AllocatorFn(Protocol):
    def __call__(
        self, mission: Mission, *, seed: int, time_limit_s: float | None
    ) -> Assignment | Allocation: ...


_REGISTRY: dict[str, AllocatorFn] = {}

_BUILTIN = (
    "sequential", "hungarian", "random_assign", "round_robin", "ga", "pso", "mopso", "game",
    "reference", "lns", "routing", "mtsp", "drl",
)
ITERATIVE: set[str] = set()
"""Methods that take an iteration budget (their function has an ``iterations`` parameter)."""
"""Modules of the built-in allocators, imported (and so registered) on first use."""


def register(name: str) -> Callable[[AllocatorFn], AllocatorFn]:
    """Register the decorated function as the allocator called ``name``."""

    def decorate(fn: AllocatorFn) -> AllocatorFn:
        if name in _REGISTRY:
            raise ValueError(f"allocator {name!r} registered twice")
        _REGISTRY[name] = fn
        if "iterations" in inspect.signature(fn).parameters:
            ITERATIVE.add(name)
        return fn

    return decorate


def allocator_names() -> list[str]:
    """Every registered method, in registration order."""
    _load_builtin()
    return list(_REGISTRY)


def allocate(
    mission: Mission, method: str, *, seed: int = 0, time_limit_s: float | None = None,
    iterations: int | None = None, options: Mapping[str, Any] | None = None,
) -> Plan:
    """Run allocator ``method`` on ``mission`` and return the scheduled, scored plan.

    ``options`` are keyword arguments only some methods take (``reference``'s
    ``hint``); one the method does not take is an error.
    """
    _load_builtin()
    if method not in _REGISTRY:
        raise KeyError(f"unknown allocator {method!r}; known: {', '.join(_REGISTRY)}")
    check_limits(time_limit_s, iterations)
    extra: dict[str, Any] = {}
    if iterations is not None:
        if method not in ITERATIVE:
            raise ValueError(f"allocator {method!r} takes no iteration budget; those that do: "
                             f"{', '.join(sorted(ITERATIVE))}")
        extra["iterations"] = iterations
    accepted = inspect.signature(_REGISTRY[method]).parameters
    unknown = [k for k in options or {} if k not in accepted or k in (
        "mission", "seed", "time_limit_s", "iterations")]
    if unknown:
        raise ValueError(f"allocator {method!r} takes no option {', '.join(unknown)}")
    extra.update(options or {})
    missing = [v.id for v in mission.vehicles if v.position is None]
    if missing:
        raise ValueError(f"vehicles {missing} have no start position to plan from")
    started = time.perf_counter()
    result = _REGISTRY[method](mission, seed=seed, time_limit_s=time_limit_s, **extra)
    wall = time.perf_counter() - started
    if not isinstance(result, Allocation):
        result = Allocation(result)
    plan = schedule(mission, result.assignment, method)
    plan.wall_time_s = wall
    plan.info = dict(result.info)
    plan.metrics = score(mission, plan)
    plan.undone = undone_reasons(mission, plan)
    if plan.undone:
        log.info("%s leaves %d of %d tasks undone: %s", method, len(plan.undone),
                    int(plan.metrics["tasks_total"]), _summarise(plan.undone))
    return plan


def _summarise(undone: dict[str, str]) -> str:
    counts: dict[str, int] = {}
    for reason in undone.values():
        counts[reason] = counts.get(reason, 0) + 1
    return ", ".join(f"{n} {reason}" for reason, n in counts.items())


def _load_builtin() -> None:
    import importlib

    for module in _BUILTIN:
        importlib.import_module(f"missions.allocators.{module}")
