"""Seeded scenarios: the GMP-DRL paper's three scales and plain waypoint pools.

Heterogeneous scenarios (:func:`paper_scenario`) place targets and vehicle
starts uniformly on a ``size x size`` map [m] (100 x 100 as in the paper) at
``ALTITUDE_M``. Every target has the chain recon -> strike -> assess. Roles
are mixed: 35% reconnaissance, 40% strike, the rest (at least one)
assessment. Distributions, all drawn from one ``random.Random(seed)``:

* capability level of a vehicle in its role's capability: U(0.5, 1.0);
* task demand: U(0.4, 1.0), so weak vehicles match strong tasks only in part;
* recon / assess tasks use the ``task_time`` resource, C_j ~ U(2, 6) [s],
  and last that long; strikes use ``ammo``, P_j in {1, 2}, and last 1 s;
* a vehicle carries ``slack * (its role's total use / role size) * U(0.7, 1.3)``
  of its resource (``slack`` = 1.3, ammunition rounded up): the fleet has
  enough in total, but the low draws bind;
* cruise speed U(2, 5) [m/s];
* max range: ``U(0.9, 1.6)`` times a fair share of a nearest-neighbour tour
  through all targets from the vehicle's start (tour / role size), plus the
  distance to the nearest target. The low draws bind; a lone vehicle of a
  role may then be unable to reach every target, so some instances cannot be
  completed at all (the benchmark reports completion against the proven
  maximum).

Waypoint pools (:func:`waypoint_pool`) are homogeneous ``visit`` missions.
"""

from __future__ import annotations

import math
import random
from pathlib import Path

from missions.model import Mission, Position, Target, Task, Vehicle, distance

ALTITUDE_M = 10.0
"""Altitude of targets and vehicle starts [m, ENU z]."""

SCALES: dict[str, tuple[int, int]] = {
    "small": (5, 5), "medium": (10, 10), "large": (20, 20),
    "40x40": (40, 40), "80x80": (80, 80), "200x200": (200, 200),
}
"""Scale name -> (vehicles, targets); three tasks per target. The first three are the
paper's; the others are the benchmark's scale study."""

CHAIN = (("recon", "task_time"), ("strike", "ammo"), ("assess", "task_time"))
"""Task kinds of every target in order, with the resource each uses."""

ROLE_OF = {"recon": "recon", "strike": "strike", "assess": "assess"}
SLACK = 1.3


def paper_scenario(scale: str, seed: int, size_m: float = 100.0) -> Mission:
    """A heterogeneous recon/strike/assess mission at one of :data:`SCALES`."""
    if scale not in SCALES:
        raise ValueError(f"unknown scale {scale!r}; known: {', '.join(SCALES)}")
    n_vehicles, n_targets = SCALES[scale]
    return _heterogeneous(f"{scale}-seed{seed}", random.Random(f"{scale}-{seed}"),
                          n_vehicles, n_targets, size_m)


def sized_scenario(n_vehicles: int, n_targets: int, seed: int, size_m: float = 100.0) -> Mission:
    """A heterogeneous mission like :func:`paper_scenario` with any fleet and target count."""
    if n_vehicles < 3 or n_targets < 1:
        raise ValueError("a heterogeneous mission needs >= 3 vehicles (one per role) "
                         "and >= 1 target")
    rng = random.Random(f"{n_vehicles}x{n_targets}-{seed}")
    return _heterogeneous(f"{n_vehicles}x{n_targets}-seed{seed}", rng, n_vehicles, n_targets,
                          size_m)


def _heterogeneous(name: str, rng: random.Random, n_vehicles: int, n_targets: int,
                   size_m: float) -> Mission:
    targets = [_target(rng, f"T{k + 1}", size_m) for k in range(n_targets)]
    roles = _roles(n_vehicles)
    vehicles = [_vehicle(rng, i + 1, role, roles.count(role), targets, size_m)
                for i, role in enumerate(roles)]
    return Mission(name=name, vehicles=vehicles, targets=targets,
                   hold_s=1.0, takeoff_alt_m=ALTITUDE_M)


def waypoint_pool(
    n_waypoints: int, n_vehicles: int, seed: int, size_m: float = 1000.0
) -> Mission:
    """A plain pool: ``n_waypoints`` visit tasks, identical vehicles, random starts."""
    rng = random.Random(f"pool-{n_waypoints}-{n_vehicles}-{seed}")
    vehicles = [Vehicle(id=i + 1, role="scout", cruise_speed_mps=5.0,
                        max_range_m=1e6, position=_point(rng, size_m))
                for i in range(n_vehicles)]
    points = [_point(rng, size_m) for _ in range(n_waypoints)]
    return Mission(name=f"pool-{n_waypoints}-seed{seed}", vehicles=vehicles, waypoints=points,
                   hold_s=1.0, takeoff_alt_m=ALTITUDE_M)


def save_mission(mission: Mission, path: Path) -> None:
    """Write ``mission`` as mission JSON (what the server and CLI accept)."""
    path.write_text(mission.model_dump_json(indent=2, exclude_none=True))


def load_mission(path: Path) -> Mission:
    """Read a mission JSON file."""
    return Mission.model_validate_json(path.read_text())


def _point(rng: random.Random, size_m: float) -> Position:
    return (round(rng.uniform(0, size_m), 2), round(rng.uniform(0, size_m), 2), ALTITUDE_M)


def _roles(n_vehicles: int) -> list[str]:
    n_recon = max(1, round(0.35 * n_vehicles))
    n_strike = max(1, round(0.40 * n_vehicles))
    n_assess = max(1, n_vehicles - n_recon - n_strike)
    n_strike = n_vehicles - n_recon - n_assess
    return ["recon"] * n_recon + ["strike"] * n_strike + ["assess"] * n_assess


def _target(rng: random.Random, target_id: str, size_m: float) -> Target:
    tasks = []
    for kind, resource in CHAIN:
        use = float(rng.randint(1, 2)) if resource == "ammo" else round(rng.uniform(2, 6), 1)
        duration = 1.0 if resource == "ammo" else use
        tasks.append(Task(kind=kind, demand=round(rng.uniform(0.4, 1.0), 2), resource=resource,
                          resource_use=use, duration_s=duration))
    return Target(id=target_id, position=_point(rng, size_m), tasks=tasks)


def _vehicle(
    rng: random.Random, vid: int, role: str, role_size: int, targets: list[Target], size_m: float
) -> Vehicle:
    start = _point(rng, size_m)
    order = [k for k, (kind, _) in enumerate(CHAIN) if ROLE_OF[kind] == role]
    resource = CHAIN[order[0]][1]
    total_use = sum(t.tasks[k].resource_use for t in targets for k in order)
    carried = SLACK * total_use / role_size * rng.uniform(0.7, 1.3)
    carried = math.ceil(carried) if resource == "ammo" else round(carried, 1)
    share = _nearest_neighbour_tour(start, [t.position for t in targets]) / role_size
    nearest = min(distance(start, t.position) for t in targets)
    return Vehicle(
        id=vid, role=role, capabilities={role: round(rng.uniform(0.5, 1.0), 2)},
        resources={resource: carried}, cruise_speed_mps=round(rng.uniform(2, 5), 2),
        max_range_m=round(rng.uniform(0.9, 1.6) * share + nearest, 1), position=start,
    )


def _nearest_neighbour_tour(start: Position, points: list[Position]) -> float:
    here, left, length = start, list(points), 0.0
    while left:
        nxt = min(left, key=lambda p: distance(here, p))
        length += distance(here, nxt)
        left.remove(nxt)
        here = nxt
    return length
