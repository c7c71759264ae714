"""A fleet flies the same with the batched cascade as with one scalar cascade per vehicle."""

from __future__ import annotations

import pytest

from sitl import fleet as fleet_module
from sitl.bench import GroundStation, free_base_port
from sitl.fleet import Fleet, FleetConfig


def _fly(batch: bool, monkeypatch: pytest.MonkeyPatch) -> list[tuple[float, float, float]]:
    """Three vehicles commanded over MAVLink: take off, then a seeded guided point each second."""
    monkeypatch.setattr(fleet_module, "BATCH_MIN_VEHICLES", 1 if batch else 10**6)
    base = free_base_port(3)
    gcs = GroundStation(base, seed=3)
    fleet = Fleet(FleetConfig(vehicles=3, speedup=0.0, base_port=base,
                              outputs=[("127.0.0.1", gcs.port)]))  # fmt: skip
    try:
        assert (fleet.autopilot is not None) is batch
        per_s = round(1.0 / fleet.clock.dt)
        for step in range(8 * per_s):
            if step % (per_s // 4) == 0:
                for v in fleet.vehicles:
                    if not v.copter.flying:
                        gcs.take_off(v.sysid)
                    elif step % per_s == 0:
                        gcs.fly_to_random_point(v.sysid, fleet.config.spacing_m)
            fleet.poll(0.0)
            fleet.step()
            gcs.drain()
        assert all(v.copter.flying and v.state.z > 2.0 for v in fleet.vehicles)
        return [v.state.position for v in fleet.vehicles]
    finally:
        fleet.close()
        gcs.close()


def test_batched_fleet_flies_as_the_scalar_one(monkeypatch: pytest.MonkeyPatch) -> None:
    scalar = _fly(False, monkeypatch)
    batch = _fly(True, monkeypatch)
    for a, b in zip(scalar, batch, strict=True):
        assert a == pytest.approx(b, abs=1e-4)
