"""Small hand-made missions shared by the mission tests."""

from __future__ import annotations

import pytest

from missions.model import Mission, Target, Task, Vehicle


def chain_mission(**overrides: object) -> Mission:
    """Two vehicles, two targets A and B with a recon -> strike chain each.

    Vehicle 1 (recon, 1 m/s) and vehicle 2 (strike, 2 m/s) start at the origin;
    A is 10 m east, B 10 m east and 10 m north; hold 1 s, recon lasts 5 s.
    """
    recon = Task(kind="recon", demand=0.5, resource="time", resource_use=5, duration_s=5)
    strike = Task(kind="strike", demand=1.0, resource="ammo", resource_use=1)
    fields: dict[str, object] = {
        "vehicles": [
            Vehicle(id=1, role="recon", capabilities={"recon": 1.0}, resources={"time": 10},
                    cruise_speed_mps=1.0, max_range_m=100, position=(0, 0, 0)),
            Vehicle(id=2, role="strike", capabilities={"strike": 0.5}, resources={"ammo": 2},
                    cruise_speed_mps=2.0, max_range_m=100, position=(0, 0, 0)),
        ],
        "targets": [
            Target(id="A", position=(10, 0, 0), tasks=[recon, strike]),
            Target(id="B", position=(10, 10, 0), tasks=[recon, strike]),
        ],
        "hold_s": 1.0,
    }
    fields.update(overrides)
    return Mission(**fields)


@pytest.fixture
def chain() -> Mission:
    return chain_mission()


def _with_vehicle(mission: Mission, index: int, **update: object) -> Mission:
    vehicles = list(mission.vehicles)
    vehicles[index] = vehicles[index].model_copy(update=update)
    return mission.model_copy(update={"vehicles": vehicles})


@pytest.fixture
def with_vehicle():  # noqa: ANN201 - returns the helper above
    """``with_vehicle(mission, index, **update)``: a copy with one vehicle changed."""
    return _with_vehicle
