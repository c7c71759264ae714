"""Per-vehicle reward of the swarm-control task: the thesis's terms, each configurable.

Distances between vehicles are measured in separation units: one unit is a
metre for the 1.5 kg quad (near-miss distance 1.5 m) and scales with the
airframe's near-miss distance, so the same terms fit the 27 g nano. All
terms except the collision penalty are summed and clipped to
[`clip_low`, `clip_high`]; a collision adds `collision` on top and ends the
episode. Setting a weight to 0 switches its term off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RewardConfig:
    idle_speed_mps: float = 0.05
    idle: float = -0.3
    assigned: float = 0.3
    distance_shaping: float = 0.8
    distance_shaping_m: float = 10.0
    progress: float = 0.4
    progress_clip_m: float = 0.5
    toward: float = 0.2
    away: float = -0.2
    inside: float = 2.5
    outside: float = -0.1
    no_target: float = -0.2
    tilt: float = -0.1
    tilt_rad: float = np.pi / 4
    low_altitude: float = -0.5
    low_altitude_m: float = 0.5
    close_neighbour_units: float = 1.0
    """Neighbours closer than this are penalised by -(1 - d) [separation units]."""
    spacing_bonus: float = 0.02
    spacing_low_units: float = 1.5
    spacing_high_units: float = 4.0
    near_miss: float = -1.0
    """Per neighbour inside the near-miss distance (beyond the thesis)."""
    completion: float = 20.0
    completion_decay: float = 0.2
    completion_floor: float = 0.3
    collision: float = -10.0
    clip_low: float = -3.0
    clip_high: float = 12.0


@dataclass
class RewardInputs:
    """Everything the reward reads for one tick, one row per vehicle (true state)."""

    speed: np.ndarray
    has_target: np.ndarray
    distance: np.ndarray
    """Distance to the current waypoint after the tick [m] (any value without a target)."""
    prev_distance: np.ndarray
    """Distance to the same waypoint before the tick [m]; NaN when the target changed."""
    v_parallel: np.ndarray
    """Velocity component toward the waypoint [m/s]."""
    inside: np.ndarray
    assigned: np.ndarray
    completions: np.ndarray
    """k of the completion made this tick (1 = first), 0 when none."""
    tilted: np.ndarray
    altitude: np.ndarray
    neighbour_distance: np.ndarray
    """(N, N) distances between vehicles [m], inf on the diagonal."""
    collided: np.ndarray
    near_miss_m: float


def compute_rewards(x: RewardInputs, cfg: RewardConfig) -> np.ndarray:
    """(N,) reward of each vehicle for one tick."""
    r = np.zeros(len(x.speed))
    has = x.has_target
    r += np.where(x.speed < cfg.idle_speed_mps, cfg.idle, 0.0)
    r += np.where(x.assigned, cfg.assigned, 0.0)
    shaping = cfg.distance_shaping * np.maximum(0.0, 1.0 - x.distance / cfg.distance_shaping_m)
    r += np.where(has, shaping, 0.0)
    step = np.nan_to_num(x.prev_distance - x.distance, nan=0.0)
    r += np.where(has, cfg.progress * np.clip(step, -cfg.progress_clip_m, cfg.progress_clip_m),
                  0.0)
    toward = np.where(x.v_parallel > 0, cfg.toward * x.v_parallel, cfg.away)
    r += np.where(has, toward, 0.0)
    r += np.where(has, np.where(x.inside, cfg.inside, cfg.outside), cfg.no_target)
    r += np.where(x.tilted, cfg.tilt, 0.0)
    r += np.where(x.altitude < cfg.low_altitude_m, cfg.low_altitude, 0.0)
    units = x.neighbour_distance * (1.5 / x.near_miss_m)
    r -= np.maximum(0.0, cfg.close_neighbour_units - units).sum(axis=1)
    band = (units >= cfg.spacing_low_units) & (units <= cfg.spacing_high_units)
    width = cfg.spacing_high_units - cfg.spacing_low_units
    above = np.where(band, units - cfg.spacing_low_units, 0.0)
    r += (cfg.spacing_bonus * above / width).sum(axis=1)
    r += cfg.near_miss * (x.neighbour_distance < x.near_miss_m).sum(axis=1)
    k = x.completions
    bonus = cfg.completion * np.maximum(cfg.completion_floor, 1.0 - cfg.completion_decay * (k - 1))
    r += np.where(k > 0, bonus, 0.0)
    r = np.clip(r, cfg.clip_low, cfg.clip_high)
    return r + np.where(x.collided, cfg.collision, 0.0)
