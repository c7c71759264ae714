"""The Gymnasium environment of the swarm-control task, and its per-vehicle vectorisation.

`SwarmEnv` is one fleet in one PyBullet world: observations (N, D), actions
(N, 3) in [-1, 1], the mean reward as the scalar reward and every vehicle's
own reward in ``info["rewards"]``. It is a Gymnasium env for any tool that
wants one. `VehicleVecEnv` turns several `SwarmEnv`s (of different fleet
sizes and airframes) into one stable-baselines3 vectorised env whose every
slot is one vehicle, so PPO learns a single policy with shared weights from
every vehicle's experience.

Each reset draws a new layout: a random waypoint pool (sometimes dense), or
crossing traffic (vehicles on a circle swapping to the opposite point), a
new speed limit, and the simulator's own randomisation (latency, noise,
mass, wind). Episodes end when the pool is exhausted (after a grace of a few
steps), at the length cap, on a crash or on a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from policies.episode import Episode
from policies.observation import HISTORY, ActionSpec, ObservationSpec, build_observation
from policies.pool import SMALL_BOUND, PoolConfig
from policies.rewards import RewardConfig, RewardInputs, compute_rewards
from policies.scenarios import Scenario, antipodal_scenario, pool_scenario, scaled_bounds
from policies.sim import SimConfig, SwarmSim


@dataclass(frozen=True)
class LayoutConfig:
    """How training layouts are drawn for one airframe."""

    speed_range_mps: tuple[float, float] = (2.0, 6.0)
    bound_scale_range: tuple[float, float] = (1.5, 4.0)
    """Horizontal stretch of the thesis's small bound."""
    waypoints_per_vehicle: tuple[int, int] = (1, 5)
    crossing_share: float = 0.35
    dense_share: float = 0.15
    crossing_spacing_m: float = 3.0
    origin_offset_m: tuple[float, float] = (60.0, 8.0)
    """Each layout is shifted by up to (horizontal, up) metres, so position says nothing."""


LAYOUTS = {
    "quad": LayoutConfig(),
    "nano": LayoutConfig(speed_range_mps=(0.8, 3.0), bound_scale_range=(0.7, 1.6),
                         crossing_spacing_m=0.8),
}


@dataclass(frozen=True)
class EnvConfig:
    n_vehicles: int = 6
    sim: SimConfig = field(default_factory=SimConfig)
    pool: PoolConfig = field(default_factory=PoolConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationSpec = field(default_factory=ObservationSpec)
    action: ActionSpec = field(default_factory=ActionSpec)
    episode_len_sec: float = 40.0
    early_termination_grace_steps: int = 10
    end_on_collision: bool = True
    layout: LayoutConfig | None = None
    """None: the airframe's entry in `LAYOUTS`."""
    safety_filter: bool = False
    """Pass the set-points through the safety filter (`policies.safety`), as the server does,
    so a policy learns corrections that work with it."""


def draw_layout(n: int, model: str, layout: LayoutConfig, rng: np.random.Generator,
                near_miss_m: float, density: float = 1.0) -> Scenario:
    """A random training layout for ``n`` vehicles of airframe ``model``, shifted at random.

    ``density`` in (0, 1] is the curriculum's: below 1 the volume is stretched by up to
    1 / density, so early training sees sparse traffic and the full density comes later.
    """
    if density < 1.0:
        lo, hi = layout.bound_scale_range
        stretch = 1.0 / max(density, 0.25) ** 0.5
        layout = replace(layout, bound_scale_range=(lo * stretch, hi * stretch),
                         crossing_spacing_m=layout.crossing_spacing_m * stretch)
    scenario = _draw_local_layout(n, layout, rng, near_miss_m)
    h, up = layout.origin_offset_m
    offset = np.array([rng.uniform(-h, h), rng.uniform(-h, h), rng.uniform(0.0, up)])
    return replace(scenario, starts=scenario.starts + offset,
                   waypoints=scenario.waypoints + offset)


def _draw_local_layout(n: int, layout: LayoutConfig, rng: np.random.Generator,
                       near_miss_m: float) -> Scenario:
    speed = float(rng.uniform(*layout.speed_range_mps))
    seed = int(rng.integers(2**31))
    u = rng.uniform()
    if n > 1 and u < layout.crossing_share:
        spacing = layout.crossing_spacing_m * float(rng.uniform(1.0, 2.0))
        radius = max(4.0 * near_miss_m / 0.6, n * spacing / (2 * math.pi)) * float(
            rng.uniform(1.0, 1.6))
        alt = float(rng.uniform(2.0, 6.0))
        return antipodal_scenario(n, radius, alt, spacing, speed, seed, jitter_m=0.1 * spacing)
    bounds = scaled_bounds(SMALL_BOUND, float(rng.uniform(*layout.bound_scale_range)))
    lo, hi = layout.waypoints_per_vehicle
    if u < layout.crossing_share + layout.dense_share:
        lo, hi = 6, 10
    waypoints = int(rng.integers(lo * n, hi * n + 1))
    return pool_scenario(n, waypoints, bounds, "distance", seed, speed,
                         spacing_m=2.5 * near_miss_m, min_separation_m=0.6)


class SwarmEnv(gym.Env):  # type: ignore[type-arg]
    """One simulated fleet flying random layouts under a learned velocity correction."""

    metadata = {"render_modes": []}
    render_mode = None

    def __init__(self, config: EnvConfig | None = None, seed: int = 0) -> None:
        self.config = config or EnvConfig()
        cfg = self.config
        self.n = cfg.n_vehicles
        self.sim = SwarmSim(self.n, cfg.sim, seed)
        self.episode = Episode(self.sim, cfg.pool)
        self.layout = cfg.layout or LAYOUTS[cfg.sim.model]
        self.near_miss_m = cfg.sim.near_miss_distance_m
        d = cfg.observation.size
        self.observation_space = gym.spaces.Box(-10.0, 10.0, (self.n, d), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self.n, 3), np.float32)
        self._rng = np.random.default_rng(seed)
        self._history = np.zeros((self.n, HISTORY, 3))
        self._prev_target = np.full(self.n, -1)
        self._prev_distance = np.full(self.n, np.nan)
        self._grace = 0
        self._fleet_obs: Any = None
        self._base = np.zeros((self.n, 3))
        self.scenario: Scenario | None = None
        self.density = 1.0
        """The curriculum's traffic density for the next layouts (see `draw_layout`)."""
        self.safety = None
        if cfg.safety_filter:
            from policies.safety import FilterConfig, SafetyFilter

            self.safety = SafetyFilter(FilterConfig.for_near_miss(self.near_miss_m))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A new layout (or ``options["scenario"]``); bodies are re-posed, not rebuilt."""
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        scenario = (options or {}).get("scenario")
        if scenario is None:
            scenario = draw_layout(self.n, self.config.sim.model, self.layout, self._rng,
                                   self.near_miss_m, self.density)
        self.scenario = scenario
        self.episode.start(scenario, int(self._rng.integers(2**31)))
        self._history[:] = 0.0
        self._grace = 0
        if self.safety is not None:
            self.safety.reset()
        pool = self.episode.pool
        assert pool is not None
        self._prev_target = pool.target.copy()
        self._prev_distance = self._distances(pool.target)
        return self._observe(), {"scenario": scenario.name}

    def _observe(self) -> np.ndarray:
        self._fleet_obs = self.episode.observe()
        self._base = self.config.action.base_velocity(self._fleet_obs, self.near_miss_m)
        return build_observation(self._fleet_obs, self._history, self.near_miss_m,
                                 self.config.observation, self._base)

    def _distances(self, targets: np.ndarray) -> np.ndarray:
        pool = self.episode.pool
        assert pool is not None
        pos = self.sim.positions()
        out = np.full(self.n, np.nan)
        has = targets >= 0
        out[has] = np.linalg.norm(pos[has] - pool.waypoints[targets[has]], axis=1)
        return out

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        cfg = self.config
        pool = self.episode.pool
        assert pool is not None and self._fleet_obs is not None
        action = np.asarray(action, dtype=float).reshape(self.n, 3)
        setpoints = cfg.action.setpoints(self._fleet_obs, action, self._base)
        if self.safety is not None:
            setpoints = self.safety.filter(self._fleet_obs, setpoints)
        self._history = np.roll(self._history, 1, axis=1)
        self._history[:, 0] = np.clip(action, -1.0, 1.0)
        held = pool.target.copy()
        events = self.episode.advance(setpoints)
        rewards = compute_rewards(self._reward_inputs(held, events), cfg.reward)
        self._prev_target = pool.target.copy()
        self._prev_distance = self._distances(pool.target)
        collided = bool(events.collided)
        crashed = bool(np.any(events.crashed))
        if pool.exhausted:
            self._grace += 1
        terminated = (
            crashed or (collided and cfg.end_on_collision)
            or self._grace > cfg.early_termination_grace_steps
        )
        truncated = not terminated and self.sim.time_s >= cfg.episode_len_sec - 1e-9
        info = {
            "rewards": rewards,
            "target": pool.target.copy(),
            "available": pool.n_available,
            "position": self.sim.positions(),
            "assigned": pool.assigned.copy(),
            "failed": pool.failed.copy(),
            "completed": pool.completed.copy(),
            "collided": collided,
            "crashed": crashed,
        }
        return self._observe(), float(rewards.mean()), terminated, truncated, info

    def _reward_inputs(self, held: np.ndarray, events: Any) -> RewardInputs:
        pool = self.episode.pool
        assert pool is not None
        pos, vel = self.sim.positions(), self.sim.velocities()
        has = held >= 0
        rel = np.zeros((self.n, 3))
        rel[has] = pool.waypoints[held[has]] - pos[has]
        dist = np.linalg.norm(rel, axis=1)
        unit = rel / np.maximum(dist, 1e-6)[:, None]
        same = (held == self._prev_target) & has
        prev = np.where(same, self._prev_distance, np.nan)
        completions = np.zeros(self.n)
        for v in events.completed:
            completions[v] = pool.completed[v]
        diff = pos[:, None, :] - pos[None, :, :]
        nd = np.sqrt((diff * diff).sum(axis=2))
        np.fill_diagonal(nd, np.inf)
        collided = np.zeros(self.n, dtype=bool)
        collided[list(events.collided)] = True
        return RewardInputs(
            speed=np.linalg.norm(vel, axis=1),
            has_target=has,
            distance=dist,
            prev_distance=prev,
            v_parallel=(vel * unit).sum(axis=1),
            inside=has & (dist <= pool.config.radius_m),
            assigned=np.isin(np.arange(self.n), events.assigned),
            completions=completions,
            tilted=self.sim.tilt_exceeded(self.config.reward.tilt_rad),
            altitude=pos[:, 2],
            neighbour_distance=nd,
            collided=collided,
            near_miss_m=self.near_miss_m,
        )

    def close(self) -> None:
        self.sim.close()


class VehicleVecEnv(VecEnv):
    """Several `SwarmEnv`s as one vectorised env with one slot per vehicle.

    Every slot of a fleet is done together when that fleet's episode ends;
    the fleet is then reset at once and its slots' ``terminal_observation``
    hold the final per-vehicle observations.
    """

    def __init__(self, envs: list[SwarmEnv]) -> None:
        if not envs:
            raise ValueError("need at least one environment")
        sizes = {e.observation_space.shape[1] for e in envs}
        if len(sizes) != 1:
            raise ValueError(f"environments disagree on the observation size: {sizes}")
        self.envs = envs
        self.slices: list[slice] = []
        start = 0
        for e in envs:
            self.slices.append(slice(start, start + e.n))
            start += e.n
        d = sizes.pop()
        obs_space = gym.spaces.Box(-10.0, 10.0, (d,), np.float32)
        act_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._actions: np.ndarray | None = None
        super().__init__(start, obs_space, act_space)
        self.episode_returns = np.zeros(start)

    def reset(self) -> np.ndarray:
        out = []
        for k, env in enumerate(self.envs):
            seed = self._seeds[self.slices[k].start]
            obs, _ = env.reset(seed=seed)
            out.append(obs)
        self._reset_seeds()
        return np.concatenate(out)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None
        obs_all, rew_all, done_all = [], [], []
        infos: list[dict[str, Any]] = []
        for env, sl in zip(self.envs, self.slices, strict=True):
            obs, _, term, trunc, info = env.step(self._actions[sl])
            rewards = info["rewards"]
            done = term or trunc
            slot_infos: list[dict[str, Any]] = [{} for _ in range(env.n)]
            if done:
                for i in range(env.n):
                    slot_infos[i]["terminal_observation"] = obs[i]
                    slot_infos[i]["TimeLimit.truncated"] = bool(trunc and not term)
                slot_infos[0]["fleet_episode"] = {
                    "completed": int(info["completed"].sum()),
                    "failed": int(info["failed"].sum()),
                    "collided": info["collided"],
                    "near_misses": env.sim.safety.near_misses,
                    "min_separation_m": env.sim.safety.min_separation_m,
                    "time_s": env.sim.time_s,
                    "exhausted": bool(env.episode.pool is not None
                                      and env.episode.pool.exhausted),
                }
                obs, _ = env.reset()
            obs_all.append(obs)
            rew_all.append(rewards)
            done_all.append(np.full(env.n, done))
            infos.extend(slot_infos)
        return (np.concatenate(obs_all), np.concatenate(rew_all).astype(np.float32),
                np.concatenate(done_all), infos)

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self._env_of(i), attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        for i in self._indices(indices):
            setattr(self._env_of(i), attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None,
                   **kwargs: Any) -> list[Any]:
        return [getattr(self._env_of(i), method_name)(*args, **kwargs)
                for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: Any, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def _env_of(self, slot: int) -> SwarmEnv:
        for env, sl in zip(self.envs, self.slices, strict=True):
            if sl.start <= slot < sl.stop:
                return env
        raise IndexError(f"slot {slot} out of range 0..{self.num_envs - 1}")
