"""One flight of a scenario: the simulated fleet, the waypoint pool, and their bookkeeping.

Both the training environment and the evaluation runner fly through this
class, so a controller is judged on exactly the loop it was trained on:
observe (late, noisy telemetry as a `FleetObservation`), command one
velocity per vehicle, advance one control tick, update the pool.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from policies.base import FleetObservation
from policies.pool import PoolConfig, WaypointPool
from policies.scenarios import Scenario
from policies.sim import SwarmSim


@dataclass
class TickEvents:
    """What happened during one control tick."""

    completed: list[int] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)
    assigned: list[int] = field(default_factory=list)
    collided: set[int] = field(default_factory=set)
    """Vehicles in PyBullet contact with another vehicle at the end of the tick."""
    crashed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


class Episode:
    """A scenario flown in a `SwarmSim` (which is reused across episodes)."""

    def __init__(self, sim: SwarmSim, pool_config: PoolConfig | None = None) -> None:
        self.sim = sim
        self.pool_config = pool_config or PoolConfig()
        self.scenario: Scenario | None = None
        self.pool: WaypointPool | None = None
        self.max_speed = np.zeros(sim.n)
        self.steps = 0

    def start(self, scenario: Scenario, seed: int | None = None) -> TickEvents:
        """Re-pose the fleet at the scenario's starts and hand out the first waypoints."""
        if scenario.n_vehicles != self.sim.n:
            raise ValueError(f"scenario has {scenario.n_vehicles} vehicles, the simulation "
                             f"{self.sim.n}")
        self.scenario = scenario
        self.sim.reset(scenario.starts, seed)
        cfg = PoolConfig(**{**self.pool_config.__dict__, "mode": scenario.mode})
        self.pool = WaypointPool(scenario.waypoints, self.sim.n, cfg, scenario.starts,
                                 scenario.max_speed_mps, scenario.routes)
        self.max_speed = np.full(self.sim.n, scenario.max_speed_mps)
        self.steps = 0
        return TickEvents(assigned=self.pool.assign(scenario.starts, 0.0))

    def observe(self) -> FleetObservation:
        """The fleet as the server would see it now (late, noisy telemetry)."""
        pool = self._pool()
        tel = self.sim.telemetry()
        n = self.sim.n
        return FleetObservation(
            positions=tel.positions,
            velocities=tel.velocities,
            targets=pool.target_positions(tel.positions),
            max_speed_mps=self.max_speed,
            vehicle_ids=np.arange(1, n + 1),
            has_target=pool.has_target(),
            attitudes=tel.attitudes,
            body_rates=tel.body_rates,
            available=np.full(n, pool.n_available),
            completed=pool.completed.copy(),
            max_accel_mps2=np.full(n, self.sim.accel_limit_mps2),
            telemetry_age_s=np.full(n, self.sim.time_s - tel.time_s),
        )

    def advance(self, setpoints: np.ndarray) -> TickEvents:
        """Fly one tick, then complete, release and assign waypoints on the true positions."""
        pool = self._pool()
        self.sim.step(setpoints)
        self.steps += 1
        pos = self.sim.positions()
        done, failed = pool.update(pos, self.sim.time_s)
        assigned = pool.assign(pos, self.sim.time_s)
        collided = {i for pair in self.sim.safety.contact_pairs for i in pair}
        return TickEvents(done, failed, assigned, collided, self.sim.crashed())

    def _pool(self) -> WaypointPool:
        if self.pool is None:
            raise RuntimeError("Episode.start must be called first")
        return self.pool
