"""In-process swarm simulation on the SITL's own physics and onboard autopilot.

No sockets and no MAVLink: a `SwarmSim` holds one `sitl.physics.World` and one
`sitl.autopilot.Autopilot` per vehicle, exactly the pieces a SITL vehicle flies
with, and advances them one server control tick at a time under a velocity
set-point per vehicle, with the horizontal speed and acceleration limits GUIDED
mode applies to SET_POSITION_TARGET_LOCAL_NED velocities (WPNAV_SPEED,
WPNAV_ACCEL). (The SITL's batched cascade, `sitl.batch_autopilot`, is slower
than this loop at these fleet sizes: its fixed per-call numpy cost exceeds
twenty scalar updates.) It also models what the server really sees: telemetry
sampled at the server's telemetry rate, up to one control tick late, with small noise.
Per episode it randomises that latency, the vehicles' true mass and a light
steady wind, so a policy does not learn the simulator's exact timing.

Vehicles start every episode airborne and still at their start points;
`reset` re-poses the bodies already in the world instead of rebuilding it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from policies.base import NEAR_MISS_M
from sitl.autopilot import Autopilot, Target
from sitl.frames import flu_to_frd, rot_enu_flu_to_euler_ned_frd
from sitl.physics import PhysicsVariant, World, control_ratio
from sitl.vehicle_models import MODELS, VehicleModel


@dataclass(frozen=True)
class SimConfig:
    """Rates, randomisation and safety thresholds of one simulated fleet."""

    model: str = "quad"
    """Airframe name in `sitl.vehicle_models.MODELS`."""
    physics_hz: float = 240.0
    """Physics step rate [Hz] (the SITL's default)."""
    autopilot_hz: float = 120.0
    """Onboard controller rate [Hz]; must divide the physics rate."""
    control_hz: float = 10.0
    """Server set-point rate [Hz]; must divide the autopilot rate."""
    telemetry_hz: float = 20.0
    """Rate of the position telemetry the server sees [Hz]."""
    max_latency_ticks: float = 1.0
    """Telemetry is up to this many control ticks old (uniform per episode)."""
    position_noise_m: float = 0.02
    velocity_noise_mps: float = 0.05
    mass_jitter: float = 0.1
    """True mass is nominal x U(1 - j, 1 + j) per episode (the autopilot assumes nominal)."""
    max_wind_mps: float = 1.0
    """Horizontal steady wind speed, uniform in [0, max] per episode, random direction."""
    randomise: bool = True
    """False: no latency, noise, wind or mass change (for deterministic checks)."""
    near_miss_m: float | None = None
    """Near-miss distance [m]; None: the airframe's default in `NEAR_MISS_M`."""
    wpnav_accel_mps2: float | None = None
    """Horizontal acceleration limit of the velocity command [m/s^2] (WPNAV_ACCEL); None:
    the SITL's default for the airframe (its braking limit); math.inf: none."""
    wpnav_speed_mps: float | None = None
    """Horizontal speed cap [m/s] (WPNAV_SPEED); None: the SITL's default (the airframe's
    limit, at most 10 m/s); math.inf: none."""

    @property
    def vehicle_model(self) -> VehicleModel:
        if self.model not in MODELS:
            raise ValueError(f"unknown airframe {self.model!r}; choose from {sorted(MODELS)}")
        return MODELS[self.model]

    @property
    def near_miss_distance_m(self) -> float:
        return self.near_miss_m if self.near_miss_m is not None else NEAR_MISS_M[self.model]


@dataclass
class Telemetry:
    """What the server would know of every vehicle at one tick (ENU, SI units)."""

    positions: np.ndarray
    velocities: np.ndarray
    attitudes: np.ndarray
    """(N, 3) roll, pitch, yaw [rad], FRD body in NED (MAVLink ATTITUDE)."""
    body_rates: np.ndarray
    """(N, 3) [rad/s; FRD]."""
    time_s: float


@dataclass
class SafetyLog:
    """Separation events over an episode, sampled at every autopilot step."""

    min_separation_m: float = math.inf
    near_misses: int = 0
    """Entries of a pair into the near-miss zone (one per approach, not per step)."""
    collisions: int = 0
    """Entries of a pair into PyBullet contact."""
    near_pairs: set[tuple[int, int]] = field(default_factory=set)
    contact_pairs: set[tuple[int, int]] = field(default_factory=set)


class SwarmSim:
    """N vehicles of one airframe in one PyBullet world, stepped per control tick.

    Args:
        n_vehicles: Fleet size (fixed for the life of the simulation).
        config: Rates, randomisation and thresholds.
        seed: Seeds the randomisation (re-seeded by `reset`).
    """

    def __init__(self, n_vehicles: int, config: SimConfig | None = None, seed: int = 0) -> None:
        if n_vehicles < 1:
            raise ValueError(f"need at least one vehicle, got {n_vehicles}")
        self.config = config or SimConfig()
        cfg = self.config
        self.model = cfg.vehicle_model
        self.n = n_vehicles
        self.world = World(cfg.physics_hz, PhysicsVariant.PYB_DRAG)
        self.physics_per_autopilot = control_ratio(cfg.physics_hz, cfg.autopilot_hz)
        self.autopilot_per_tick = control_ratio(cfg.autopilot_hz, cfg.control_hz)
        self.telemetry_every = max(1, round(cfg.autopilot_hz / cfg.telemetry_hz))
        self.dt = 1.0 / cfg.control_hz
        ap_dt = 1.0 / cfg.autopilot_hz
        self.autopilots = [Autopilot(self.model, ap_dt) for _ in range(n_vehicles)]
        lim = self.model.limits
        accel = lim.decel_xy_mps2 if cfg.wpnav_accel_mps2 is None else cfg.wpnav_accel_mps2
        speed = (min(10.0, lim.max_speed_xy_mps) if cfg.wpnav_speed_mps is None
                 else cfg.wpnav_speed_mps)
        # As `Target` takes them: None is no limit.
        self._accel_xy = None if math.isinf(accel) else float(accel)
        self._speed_xy = None if math.isinf(speed) else float(speed)
        for i in range(n_vehicles):
            self.world.add_vehicle(self.model, (3.0 * i, 0.0, 0.0))
        self._uids = {self.world.body_id(i): i for i in range(n_vehicles)}
        self._contact_reach_m = 2.0 * self._bounding_radius()
        """Centres further apart than this cannot touch, so no contact query is needed."""
        self._pairs = np.triu_indices(n_vehicles, 1)
        self.rng = np.random.default_rng(seed)
        self.time_s = 0.0
        self.safety = SafetyLog()
        self._samples: list[tuple[float, np.ndarray]] = []
        self._latency_s = 0.0
        self._now = self._sample()
        """The state at the end of the latest tick (as `_sample` lays it out)."""
        self.distance_m = np.zeros(n_vehicles)
        self._last_pos = np.zeros((n_vehicles, 3))

    @property
    def accel_limit_mps2(self) -> float:
        """The vehicles' horizontal acceleration limit [m/s^2] (WPNAV_ACCEL, or the braking
        the airframe plans with when the velocity command is not limited)."""
        return self._accel_xy if self._accel_xy is not None else self.model.limits.decel_xy_mps2

    # --- episode ---------------------------------------------------------------------

    def reset(self, starts: np.ndarray, seed: int | None = None) -> None:
        """Put every vehicle at rest, hovering at ``starts`` (N, 3) [m; ENU]."""
        starts = np.asarray(starts, dtype=float)
        if starts.shape != (self.n, 3):
            raise ValueError(f"starts must have shape ({self.n}, 3), got {starts.shape}")
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        cfg, m = self.config, self.model
        rnd = cfg.randomise
        for i in range(self.n):
            yaw = float(self.rng.uniform(-math.pi, math.pi)) if rnd else 0.0
            self.world.reset_vehicle(i, starts[i], yaw, motor_rpm=m.hover_rpm)
            mass = m.mass_kg * (float(self.rng.uniform(1 - cfg.mass_jitter, 1 + cfg.mass_jitter))
                                if rnd else 1.0)
            p.changeDynamics(self.world.body_id(i), -1, mass=mass,
                             physicsClientId=self.world.client)
            self.autopilots[i].reset(yaw)
        if rnd:
            speed = float(self.rng.uniform(0.0, cfg.max_wind_mps))
            heading = float(self.rng.uniform(-math.pi, math.pi))
            self.world.wind_enu = (speed * math.cos(heading), speed * math.sin(heading), 0.0)
            self._latency_s = float(self.rng.uniform(0.0, cfg.max_latency_ticks)) * self.dt
        else:
            self.world.wind_enu = (0.0, 0.0, 0.0)
            self._latency_s = 0.0
        self.time_s = 0.0
        self.safety = SafetyLog()
        self.distance_m = np.zeros(self.n)
        self._last_pos = self.positions()
        self._now = self._sample()
        self._samples = [(0.0, self._now)]

    # --- stepping --------------------------------------------------------------------

    def step(self, velocity_setpoints: np.ndarray) -> None:
        """Fly one control tick with one ENU velocity set-point [m/s] per vehicle."""
        v = np.nan_to_num(np.asarray(velocity_setpoints, dtype=float), nan=0.0, posinf=0.0,
                          neginf=0.0)
        targets = [Target(velocity=(float(a), float(b), float(c)), max_speed_xy=self._speed_xy,
                          max_accel_xy=self._accel_xy) for a, b, c in v]
        world, aps = self.world, self.autopilots
        ap_dt = 1.0 / self.config.autopilot_hz
        for k in range(self.autopilot_per_tick):
            for i in range(self.n):
                world.set_motor_speeds(i, aps[i].update(world.state(i), targets[i]))
            for _ in range(self.physics_per_autopilot):
                world.step()
            self.time_s += ap_dt
            self._check_safety()
            if (k + 1) % self.telemetry_every == 0:
                self._samples.append((self.time_s, self._sample()))
        last_t, last = self._samples[-1]
        self._now = last if last_t == self.time_s else self._sample()
        pos = self.positions()
        self.distance_m += np.linalg.norm(pos - self._last_pos, axis=1)
        self._last_pos = pos
        horizon = self.time_s - self._latency_s - 2.0 * self.dt
        while len(self._samples) > 2 and self._samples[1][0] < horizon:
            self._samples.pop(0)

    def _check_safety(self) -> None:
        s = self.safety
        closest = math.inf
        if self.n > 1:
            pos = self.positions()
            a, b = self._pairs
            d = pos[a] - pos[b]
            dist = np.sqrt(np.einsum("ij,ij->i", d, d))
            closest = float(dist.min())
            s.min_separation_m = min(s.min_separation_m, closest)
            close = np.flatnonzero(dist < self.config.near_miss_distance_m)
            if close.size or s.near_pairs:
                near = {(int(a[k]), int(b[k])) for k in close}
                s.near_misses += len(near - s.near_pairs)
                s.near_pairs = near
        if s.contact_pairs or closest < self._contact_reach_m:
            contacts = self.vehicle_contacts()
        else:
            contacts = set()
        if contacts or s.contact_pairs:
            s.collisions += len(contacts - s.contact_pairs)
            s.contact_pairs = contacts

    def _bounding_radius(self) -> float:
        """Radius [m] around a vehicle's base position that holds all of its collision shape."""
        uid = self.world.body_id(0)
        lo, hi = (np.asarray(c) for c in p.getAABB(uid, -1, physicsClientId=self.world.client))
        base, _ = p.getBasePositionAndOrientation(uid, physicsClientId=self.world.client)
        centre = (lo + hi) / 2.0
        return float(np.linalg.norm(hi - lo) / 2.0 + np.linalg.norm(centre - np.asarray(base)))

    def vehicle_contacts(self) -> set[tuple[int, int]]:
        """Pairs (i < j) of vehicles whose bodies touch now (PyBullet contacts)."""
        pairs: set[tuple[int, int]] = set()
        for c in p.getContactPoints(physicsClientId=self.world.client):
            a, b = self._uids.get(c[1]), self._uids.get(c[2])
            if a is not None and b is not None and a != b:
                pairs.add((min(a, b), max(a, b)))
        return pairs

    # --- state -----------------------------------------------------------------------

    def positions(self) -> np.ndarray:
        """(N, 3) true positions [m; ENU]."""
        state = self.world.state
        return np.array([(s.x, s.y, s.z) for s in map(state, range(self.n))])

    def velocities(self) -> np.ndarray:
        """(N, 3) true velocities [m/s; ENU]."""
        return np.array([self.world.state(i).velocity for i in range(self.n)])

    def _sample(self) -> np.ndarray:
        """(N, 12) position, velocity, attitude (NED/FRD Euler) and FRD body rates."""
        rows = []
        for i in range(self.n):
            s = self.world.state(i)
            rows.append((*s.position, *s.velocity, *rot_enu_flu_to_euler_ned_frd(s.rot),
                         *flu_to_frd(s.p, s.q, s.r)))
        return np.array(rows)

    def telemetry(self) -> Telemetry:
        """The latest telemetry the server would hold now: late by the episode's latency."""
        due = self.time_s - self._latency_s + 1e-9
        stamp, sample = self._samples[0]
        for t, s in self._samples:
            if t <= due:
                stamp, sample = t, s
        data = sample.copy()
        if self.config.randomise:
            data[:, 0:3] += self.rng.normal(0.0, self.config.position_noise_m, (self.n, 3))
            data[:, 3:6] += self.rng.normal(0.0, self.config.velocity_noise_mps, (self.n, 3))
        return Telemetry(data[:, 0:3], data[:, 3:6], data[:, 6:9], data[:, 9:12], stamp)

    def tilt_exceeded(self, limit_rad: float = math.pi / 4) -> np.ndarray:
        """(N,) bool: |roll| or |pitch| beyond ``limit_rad`` (true state)."""
        att = self._now[:, 6:8]
        return np.any(np.abs(att) > limit_rad, axis=1)

    def crashed(self) -> np.ndarray:
        """(N,) bool: on the ground or flipped past 80 degrees."""
        att = self._now[:, 6:8]
        z = self._now[:, 2]
        return (z < 0.05) | np.any(np.abs(att) > math.radians(80.0), axis=1)

    def close(self) -> None:
        self.world.close()
