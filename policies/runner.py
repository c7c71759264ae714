"""Fly one scenario with any controller and measure what users feel.

`run_episode` is the evaluation loop shared by the benchmark, the
evaluation tables and training's periodic checks: the controller gets a
`FleetObservation` each control tick (late, noisy telemetry, as from the
server) and returns velocity set-points; the pool completes and hands out
waypoints. Collisions do not end the flight here: they are counted, as are
near-misses, and the flight goes on until the pool is done or time is up.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from policies.base import Controller
from policies.episode import Episode
from policies.pool import PoolConfig
from policies.scenarios import Scenario
from policies.sim import SimConfig, SwarmSim


@dataclass
class EpisodeResult:
    """Task and safety metrics of one flight."""

    scenario: str
    controller: str
    vehicles: int
    waypoints: int
    completed: int
    failed: int
    """Claims released after a timeout or stagnation."""
    distance_m: float
    """Summed over the fleet."""
    mission_time_s: float
    """Until the last waypoint was completed (or the time cap)."""
    min_separation_m: float
    near_misses: int
    collisions: int
    finished: bool
    """Every waypoint completed before the time cap."""
    wall_s: float
    trajectories: list[list[list[float]]] = field(default_factory=list, repr=False)
    """Per vehicle, positions sampled once a second (only when asked for)."""

    @property
    def completion(self) -> float:
        return self.completed / self.waypoints if self.waypoints else 1.0

    def as_dict(self, with_trajectories: bool = False) -> dict[str, object]:
        out = asdict(self)
        out["completion"] = self.completion
        if not with_trajectories:
            out.pop("trajectories")
        return out


def run_episode(
    controller: Controller,
    scenario: Scenario,
    sim: SwarmSim | SimConfig | None = None,
    pool_config: PoolConfig | None = None,
    max_time_s: float = 300.0,
    seed: int = 0,
    record_trajectories: bool = False,
) -> EpisodeResult:
    """Fly ``scenario`` with ``controller`` until the pool is done or ``max_time_s`` passes.

    ``sim`` may be a running `SwarmSim` of the scenario's fleet size (reused,
    re-posed) or a `SimConfig` (a simulation is built and closed here).
    """
    own = not isinstance(sim, SwarmSim)
    world = SwarmSim(scenario.n_vehicles, sim, seed) if own else sim  # type: ignore[arg-type]
    assert isinstance(world, SwarmSim)
    wall0 = time.perf_counter()
    try:
        episode = Episode(world, pool_config)
        episode.start(scenario, seed)
        controller.reset()
        pool = episode.pool
        assert pool is not None
        last_done_s = 0.0
        tracks: list[list[list[float]]] = [[] for _ in range(world.n)]
        next_sample = 0.0
        while world.time_s < max_time_s - 1e-9 and not pool.exhausted:
            if record_trajectories and world.time_s >= next_sample - 1e-9:
                for i, p in enumerate(world.positions()):
                    tracks[i].append([round(float(c), 3) for c in p])
                next_sample += 1.0
            events = episode.advance(controller.setpoints(episode.observe()))
            if events.completed:
                last_done_s = world.time_s
        if record_trajectories:
            for i, p in enumerate(world.positions()):
                tracks[i].append([round(float(c), 3) for c in p])
        safety = world.safety
        finished = pool.n_completed == len(pool.waypoints)
        return EpisodeResult(
            scenario=scenario.name,
            controller=getattr(controller, "name", type(controller).__name__),
            vehicles=world.n,
            waypoints=len(pool.waypoints),
            completed=pool.n_completed,
            failed=int(pool.failed.sum()),
            distance_m=float(world.distance_m.sum()),
            mission_time_s=last_done_s if finished else world.time_s,
            min_separation_m=float(safety.min_separation_m),
            near_misses=safety.near_misses,
            collisions=safety.collisions,
            finished=finished,
            wall_s=time.perf_counter() - wall0,
            trajectories=tracks if record_trajectories else [],
        )
    finally:
        if own:
            world.close()


def summarise(results: list[EpisodeResult]) -> dict[str, float]:
    """Means (and worst cases for safety) over several flights."""
    if not results:
        return {}
    return {
        "runs": len(results),
        "completion": float(np.mean([r.completion for r in results])),
        "failed": float(np.mean([r.failed for r in results])),
        "distance_m": float(np.mean([r.distance_m for r in results])),
        "mission_time_s": float(np.mean([r.mission_time_s for r in results])),
        "min_separation_m": float(np.min([r.min_separation_m for r in results])),
        "near_misses": float(np.mean([r.near_misses for r in results])),
        "collisions": float(np.sum([r.collisions for r in results])),
        "unfinished": int(sum(not r.finished for r in results)),
    }
