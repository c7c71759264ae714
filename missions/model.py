"""The mission model: vehicles, targets and their ordered task chains.

Positions are local ENU metres relative to the mission's home (x east, y north,
z up); ``z`` of a task is the altitude it is flown at. Kinds, capabilities and
resources are data, not code: the same model describes a plain waypoint pool
(one unordered ``visit`` task per target), the GMP-DRL scenario
(reconnaissance -> strike -> assessment chains) or a search-and-rescue mission
(locate -> deliver -> confirm).

A vehicle can do a task when its level in the task's capability is above zero;
how well it does it (the matching degree) is ``min(1, level / demand)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Self

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Position = tuple[float, float, float]
"""Local ENU position [m; x east, y north, z up] relative to home."""

SystemId = Annotated[int, Field(ge=1, le=250, description="MAVLink system id of the vehicle")]
Point2 = tuple[float, float]
"""Horizontal ENU position [m; x east, y north]."""


class _Strict(BaseModel):
    """No unknown fields, immutable, and every number finite (NaN and inf are refused)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Vehicle(_Strict):
    """One vehicle of the fleet, as the planner sees it."""

    id: SystemId
    role: str = Field("generic", description="Free-form role name, e.g. 'recon', 'strike'.")
    capabilities: dict[str, Annotated[float, Field(ge=0)]] = Field(
        default_factory=lambda: {"visit": 1.0},
        description="Capability name -> level (0 = cannot do it).",
    )
    resources: dict[str, Annotated[float, Field(ge=0)]] = Field(
        default_factory=dict, description="Consumable resource name -> amount carried."
    )
    cruise_speed_mps: float = Field(5.0, gt=0, le=30, description="Planning speed [m/s].")
    max_range_m: float = Field(10_000.0, gt=0, description="Maximum route length [m].")
    position: Position | None = Field(
        None, description="Start position [m, ENU]; omitted = where the vehicle reports it is."
    )

    def level(self, capability: str) -> float:
        """Capability level for ``capability`` (0 when the vehicle lacks it)."""
        return self.capabilities.get(capability, 0.0)


class Task(_Strict):
    """One task of a target's chain."""

    kind: str = Field("visit", min_length=1, description="Task kind, e.g. 'visit', 'strike'.")
    capability: str | None = Field(
        None, description="Capability the task needs; defaults to the kind."
    )
    demand: float = Field(1.0, gt=0, description="Capability level the task asks for.")
    resource: str | None = Field(None, description="Consumable resource the task uses.")
    resource_use: float = Field(0.0, ge=0, description="Amount of the resource used.")
    duration_s: float = Field(0.0, ge=0, description="Time spent at the target [s].")

    @property
    def needs(self) -> str:
        """The capability name this task requires."""
        return self.capability or self.kind


class Target(_Strict):
    """A place with an ordered chain of tasks (each starts after the previous ends)."""

    id: str = Field(min_length=1, max_length=64)
    position: Position
    tasks: list[Task] = Field(default_factory=lambda: [Task()], min_length=1)


class Zone(_Strict):
    """One geofence zone of the flight area [m; ENU]: a polygon or a circle, to stay inside
    (inclusion) or out of (exclusion), as a QGC plan's geofence has them."""

    inclusion: bool = True
    polygon: list[Point2] | None = Field(None, min_length=3, description="Vertices, in order.")
    center: Point2 | None = Field(None, description="A circle's centre.")
    radius_m: float | None = Field(None, gt=0, description="A circle's radius [m].")

    @model_validator(mode="after")
    def _one_shape(self) -> Self:
        circle = self.center is not None and self.radius_m is not None
        if (self.polygon is not None) == circle or (self.center is None) != (self.radius_m is None):
            raise ValueError("a zone is either a polygon or a circle (center and radius_m)")
        return self

    def contains(self, x: float, y: float) -> bool:
        """True if (x, y) lies inside the zone (ray casting for a polygon)."""
        if self.polygon is None:
            assert self.center is not None and self.radius_m is not None
            return math.hypot(x - self.center[0], y - self.center[1]) <= self.radius_m
        inside = False
        pts = self.polygon
        for (x1, y1), (x2, y2) in zip(pts, pts[1:] + pts[:1], strict=True):
            if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
        return inside


def outside_area(zones: list[Zone], x: float, y: float) -> Zone | None:
    """The first zone that (x, y) breaks: outside an inclusion or inside an exclusion zone."""
    for zone in zones:
        if zone.contains(x, y) != zone.inclusion:
            return zone
    return None


@dataclass(frozen=True)
class TaskSpec:
    """A task flattened out of its target, with everything a planner needs."""

    id: str
    index: int
    target_id: str
    order: int
    position: Position
    task: Task
    predecessor: int | None
    """Index (into ``Mission.task_specs``) of the task that must finish first."""


class Mission(_Strict):
    """What a client submits: who flies, where, and what to do there."""

    name: str = Field("mission", min_length=1, max_length=128)
    vehicles: list[Vehicle] = Field(min_length=1)
    targets: list[Target] = Field(default_factory=list)
    waypoints: list[Position] | None = Field(
        None, description="Shorthand: each waypoint becomes a target with one 'visit' task."
    )
    radius_m: float = Field(2.0, gt=0, le=100, description="A task is reached inside this.")
    hold_s: float = Field(1.0, ge=0, le=600, description="Time to hold inside the radius [s].")
    takeoff_alt_m: float = Field(10.0, gt=0, le=500, description="Take-off altitude [m].")
    flight_area: list[Zone] = Field(
        default_factory=list,
        description="Geofence zones every target must keep (inside each inclusion zone, "
        "outside each exclusion zone); empty: the server's configured bounds only.",
    )
    rally_points: list[Position] = Field(
        default_factory=list, description="Rally points [m, ENU] (a QGC plan's rally list)."
    )
    origin: tuple[float, float, float] | None = Field(
        None,
        description="Geodetic origin (lat [deg], lon [deg], alt [m AMSL]) of the mission's ENU "
        "frame when known (a QGC plan's planned home); needed to export a route as a .plan.",
    )

    @field_validator("vehicles")
    @classmethod
    def _unique_vehicle_ids(cls, vehicles: list[Vehicle]) -> list[Vehicle]:
        _require_unique([v.id for v in vehicles], "vehicle ids")
        return vehicles

    @field_validator("targets")
    @classmethod
    def _unique_target_ids(cls, targets: list[Target]) -> list[Target]:
        _require_unique([t.id for t in targets], "target ids")
        return targets

    @model_validator(mode="after")
    def _expand_and_check(self) -> Self:
        if self.waypoints:
            extra = [Target(id=f"wp{i + 1}", position=p) for i, p in enumerate(self.waypoints)]
            object.__setattr__(self, "targets", [*self.targets, *extra])
            object.__setattr__(self, "waypoints", None)
        if not self.targets:
            raise ValueError("a mission needs at least one target or waypoint")
        ids = [t.id for t in self.targets]
        if len(set(ids)) != len(ids):
            raise ValueError("target ids must be unique (a waypoint's id 'wpN' is taken)")
        offered = {c for v in self.vehicles for c, level in v.capabilities.items() if level > 0}
        for target in self.targets:
            for task in target.tasks:
                if task.needs not in offered:
                    raise ValueError(
                        f"target {target.id!r}: no vehicle has capability {task.needs!r} "
                        f"for task kind {task.kind!r}"
                    )
        return self

    def task_specs(self) -> list[TaskSpec]:
        """All tasks in a stable order: target by target, chain order within."""
        specs: list[TaskSpec] = []
        for target in self.targets:
            for order, task in enumerate(target.tasks):
                predecessor = len(specs) - 1 if order > 0 else None
                specs.append(
                    TaskSpec(
                        id=f"{target.id}/{order}",
                        index=len(specs),
                        target_id=target.id,
                        order=order,
                        position=target.position,
                        task=task,
                        predecessor=predecessor,
                    )
                )
        return specs

    def vehicle(self, vehicle_id: int) -> Vehicle:
        """The vehicle with this system id."""
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(f"no vehicle {vehicle_id} in mission {self.name!r}")

    def with_positions(self, positions: dict[int, Position], *, override: bool = False) -> Mission:
        """A copy with start positions from ``positions``.

        By default only vehicles without a position get one (offline planning);
        with ``override`` the given positions win (a live fleet, where the
        reported position is the truth).
        """
        vehicles = [
            v.model_copy(update={"position": positions[v.id]})
            if v.id in positions and (override or v.position is None)
            else v
            for v in self.vehicles
        ]
        return self.model_copy(update={"vehicles": vehicles})

    def service_s(self, task: Task) -> float:
        """Time a vehicle spends at a task: the hold plus the task's own duration [s]."""
        return self.hold_s + task.duration_s


def _require_unique(ids: list[int] | list[str], what: str) -> None:
    if len(set(ids)) != len(ids):
        raise ValueError(f"{what} must be unique, got {ids}")


def distance(a: Position, b: Position) -> float:
    """Straight-line distance between two ENU positions [m]."""
    return math.dist(a, b)
