"""The per-vehicle observation of the learned controller, and how its actions become set-points.

One function builds the observation from a `FleetObservation`, for training
and for flight alike, so the server feeds the network exactly what it was
trained on. Every row is one vehicle; the network's weights are shared, so a
fleet of any size is one batch.

Layout (version `OBS_VERSION`), in this order:

* own state: altitude / 20 m (1), roll, pitch, sin and cos of yaw (4),
  velocity / speed limit (3), body rates / 5 rad/s (3);
* the last ``HISTORY`` actions, newest first (3 each);
* waypoint: unit direction (3), log(1 + distance) (1), has-target (1),
  log(1 + available waypoints) (1), own completions / 10 (1);
* the base velocity / speed limit (3): the guidance law's, or ORCA's for a
  policy whose action corrects ORCA (`ActionSpec.base`);
* airframe: speed limit / 10 m/s (1), near-miss distance [m] (1);
* the K nearest other airborne vehicles, nearest first, each: relative
  position / scale (3), relative velocity / speed limit (3), distance / scale
  (1), time to closest approach / 5 s (1), closest-approach distance / scale
  (1), mask (1); the scale is four near-miss distances, padding is zeros.

Non-finite inputs become zeros and every feature is clipped to +-10.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from policies.base import FleetObservation
from policies.guidance import guidance_velocity
from policies.orca import OrcaController

OBS_VERSION = 2
"""2: the own horizontal position is no longer observed (version 1 had it, and a policy
learned to depend on where in the world it flew); only the altitude is."""
HISTORY = 5
"""Actions remembered: 0.5 s at the 10 Hz control rate."""
OWN_FEATURES = 11 + 3 * HISTORY + 7 + 3 + 2
NEIGHBOUR_FEATURES = 10


@dataclass(frozen=True)
class ObservationSpec:
    """What fixes the observation's layout: a policy is only valid for one spec."""

    neighbours: int = 6
    """K: how many nearest neighbours each vehicle sees."""
    version: int = OBS_VERSION

    @property
    def size(self) -> int:
        return OWN_FEATURES + NEIGHBOUR_FEATURES * self.neighbours

    def as_dict(self) -> dict[str, int]:
        return {"version": self.version, "neighbours": self.neighbours, "size": self.size}


ACTION_BASES = ("guidance", "orca")


@dataclass(frozen=True)
class ActionSpec:
    """How a normalised action in [-1, 1]^3 becomes a velocity set-point [m/s].

    The action is a bounded correction added to a base velocity: the guidance
    law's (straight at the waypoint) or ORCA's (the guidance velocity already
    corrected for the neighbours), so that a zero action flies that controller.
    """

    horizontal_fraction: float = 1.0
    """Largest horizontal correction, as a fraction of the speed limit."""
    vertical_mps: float = 1.0
    """Largest vertical correction [m/s]."""
    max_vertical_mps: float = 2.0
    """Vertical set-point limit after the correction [m/s]."""
    base: str = "guidance"
    """What the correction is added to: one of `ACTION_BASES`."""
    shield: bool = False
    """Pass base + correction through ORCA as the preferred velocity, so the learned
    correction can speed a vehicle up or steer it, but not into a neighbour's
    forbidden half-plane."""
    gate: float = 0.0
    """Traffic gate, in near-miss distances: the correction applies in full while another
    airborne vehicle is, or within `GATE_HORIZON_S` will be, closer than ``gate`` near-miss
    distances, and fades to nothing at twice that; a vehicle with nobody near flies its
    base controller exactly. 0 turns the gate off (the correction always applies)."""
    handback: float = 0.0
    """Hand-back distance, in near-miss distances: while another vehicle is, or within
    `GATE_HORIZON_S` will be, closer than this, the correction fades out (gone at the
    near-miss distance itself), so a conflict about to happen is the base controller's
    (ORCA's) to resolve. 0 turns it off."""

    def __post_init__(self) -> None:
        if not (self.gate >= 0.0 and (self.handback == 0.0 or self.handback > 1.0)):
            raise ValueError(f"gate must be >= 0 and handback 0 or > 1 near-miss distances, "
                             f"got gate {self.gate}, handback {self.handback}")
        if self.base not in ACTION_BASES:
            raise ValueError(f"unknown action base {self.base!r}; known: "
                             f"{', '.join(ACTION_BASES)}")

    def base_velocity(self, obs: FleetObservation, near_miss_m: float) -> np.ndarray:
        """(N, 3) base velocities [m/s; ENU]; ORCA's radius follows ``near_miss_m``."""
        if self.base == "orca":
            return _orca(near_miss_m, self.max_vertical_mps).setpoints(obs)
        return guidance_velocity(obs, max_vertical_mps=self.max_vertical_mps)

    def correction_scale(self, obs: FleetObservation, near_miss_m: float) -> np.ndarray:
        """(N,) in [0, 1]: how much of each vehicle's correction the gates let through."""
        nearest = predicted_nearest(obs)
        scale = np.ones(len(obs))
        if self.gate > 0.0:
            scale *= _gate(nearest, self.gate * near_miss_m)
        if self.handback > 1.0:
            scale *= np.clip((nearest - near_miss_m) / ((self.handback - 1.0) * near_miss_m),
                             0.0, 1.0)
        return scale

    def setpoints(self, obs: FleetObservation, actions: np.ndarray,
                  base: np.ndarray | None = None, near_miss_m: float = 1.5) -> np.ndarray:
        """Base + bounded correction, clipped to each vehicle's speed limits (then shielded).

        ``base`` is `base_velocity` when the caller has it already (it built the
        observation from it); otherwise it is computed here.
        """
        a = np.clip(np.nan_to_num(np.asarray(actions, dtype=float)), -1.0, 1.0)
        vmax = obs.max_speed_mps
        corr = np.empty_like(a)
        corr[:, :2] = a[:, :2] * (self.horizontal_fraction * vmax)[:, None]
        corr[:, 2] = a[:, 2] * self.vertical_mps
        if self.gate > 0.0 or self.handback > 0.0:
            corr *= self.correction_scale(obs, near_miss_m)[:, None]
        if base is None:
            base = self.base_velocity(obs, near_miss_m)
        v = base + corr
        speed = np.linalg.norm(v[:, :2], axis=1)
        scale = np.where(speed > vmax, vmax / np.maximum(speed, 1e-9), 1.0)
        v[:, :2] *= scale[:, None]
        v[:, 2] = np.clip(v[:, 2], -self.max_vertical_mps, self.max_vertical_mps)
        if self.shield:
            v = _orca(near_miss_m, self.max_vertical_mps).setpoints(obs, preferred=v)
        return v


GATE_HORIZON_S = 2.0
"""How far ahead the traffic gate looks for a closest approach [s]."""


def predicted_nearest(obs: FleetObservation, horizon_s: float = GATE_HORIZON_S) -> np.ndarray:
    """(N,) distance [m] to the nearest other airborne vehicle, now or at the closest
    approach within ``horizon_s`` at constant velocities; inf when there is none."""
    n = len(obs)
    others_p, others_v = obs.all_positions(), obs.all_velocities()
    if n == 0 or len(others_p) < 2:
        return np.full(n, np.inf)
    rel_p = others_p[None, :, :] - obs.positions[:, None, :]
    rel_v = others_v[None, :, :] - obs.velocities[:, None, :]
    vv = (rel_v * rel_v).sum(axis=2)
    t = np.clip(-(rel_p * rel_v).sum(axis=2) / np.maximum(vv, 1e-9), 0.0, horizon_s)
    d = np.linalg.norm(rel_p + rel_v * t[..., None], axis=2)
    d[np.arange(n), np.arange(n)] = np.inf
    return np.nan_to_num(d.min(axis=1), nan=np.inf)


def traffic_gate(obs: FleetObservation, radius_m: float,
                 horizon_s: float = GATE_HORIZON_S) -> np.ndarray:
    """(N,) in [0, 1]: 1 while the nearest (now or within ``horizon_s``, at constant
    velocities) other airborne vehicle is within ``radius_m``, 0 beyond twice that."""
    return _gate(predicted_nearest(obs, horizon_s), radius_m)


def _gate(nearest_m: np.ndarray, radius_m: float) -> np.ndarray:
    """1 within ``radius_m``, fading linearly to 0 at twice it."""
    return np.clip(2.0 - nearest_m / radius_m, 0.0, 1.0)


@lru_cache(maxsize=8)
def _orca(near_miss_m: float, max_vertical_mps: float) -> OrcaController:
    """One (stateless) ORCA controller per airframe setting."""
    return OrcaController.for_near_miss(near_miss_m, max_vertical_mps=max_vertical_mps)


def build_observation(
    obs: FleetObservation,
    history: np.ndarray,
    near_miss_m: float,
    spec: ObservationSpec,
    base: np.ndarray | None = None,
) -> np.ndarray:
    """(N, spec.size) float32 observations; ``history`` is (N, HISTORY, 3), newest first.

    ``base`` is the velocity the action corrects (`ActionSpec.base_velocity`);
    None means the guidance law's.
    """
    obs = _finite(obs)
    n = len(obs)
    vmax = np.maximum(np.asarray(obs.max_speed_mps, dtype=float), 0.1)
    pos, vel = obs.positions, obs.velocities
    att = obs.attitudes if obs.attitudes is not None else np.zeros((n, 3))
    rates = obs.body_rates if obs.body_rates is not None else np.zeros((n, 3))
    has = obs.target_mask()
    rel = obs.targets - pos
    dist = np.linalg.norm(rel, axis=1)
    unit = np.where(has[:, None], rel / np.maximum(dist, 1e-6)[:, None], 0.0)
    avail = obs.available if obs.available is not None else np.zeros(n)
    done = obs.completed if obs.completed is not None else np.zeros(n)
    own = [
        pos[:, 2:3] / 20.0,
        att[:, 0:1], att[:, 1:2], np.sin(att[:, 2:3]), np.cos(att[:, 2:3]),
        vel / vmax[:, None],
        rates / 5.0,
        history.reshape(n, -1),
        unit, np.log1p(np.where(has, dist, 0.0))[:, None], has[:, None].astype(float),
        np.log1p(np.asarray(avail, float))[:, None], np.asarray(done, float)[:, None] / 10.0,
        (guidance_velocity(obs) if base is None else np.asarray(base, float)) / vmax[:, None],
        (vmax / 10.0)[:, None], np.full((n, 1), near_miss_m),
    ]
    neigh = _neighbour_features(obs, vmax, 4.0 * near_miss_m, spec.neighbours)
    out = np.concatenate([*own, neigh], axis=1)
    out = np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(out, -10.0, 10.0).astype(np.float32)


def _finite(obs: FleetObservation) -> FleetObservation:
    """The observation with every non-finite number replaced by zero."""
    def clean(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if np.isfinite(a).all():  # the usual case: no copy
            return a
        return np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)

    def clean_optional(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else clean(a)
    return replace(
        obs, positions=clean(obs.positions), velocities=clean(obs.velocities),
        targets=clean(obs.targets), max_speed_mps=clean(obs.max_speed_mps),
        attitudes=clean_optional(obs.attitudes), body_rates=clean_optional(obs.body_rates),
        obstacle_positions=clean(obs.obstacle_positions),
        obstacle_velocities=clean(obs.obstacle_velocities))


def _neighbour_features(
    obs: FleetObservation, vmax: np.ndarray, scale: float, k: int
) -> np.ndarray:
    n = len(obs)
    out = np.zeros((n, k, NEIGHBOUR_FEATURES))
    others_p, others_v = obs.all_positions(), obs.all_velocities()
    m = len(others_p)
    if k == 0 or m < 2:
        return out.reshape(n, -1)
    rel_p = others_p[None, :, :] - obs.positions[:, None, :]
    rel_v = others_v[None, :, :] - obs.velocities[:, None, :]
    d = np.linalg.norm(rel_p, axis=2)
    d[np.arange(n), np.arange(n)] = np.inf
    order = np.argsort(d, axis=1)[:, :k]
    rows = np.arange(n)[:, None]
    p_k, v_k, d_k = rel_p[rows, order], rel_v[rows, order], d[rows, order]
    valid = np.isfinite(d_k)
    vv = (v_k * v_k).sum(axis=2)
    t_cpa = np.clip(-(p_k * v_k).sum(axis=2) / np.maximum(vv, 1e-6), 0.0, 5.0)
    d_cpa = np.linalg.norm(p_k + v_k * t_cpa[..., None], axis=2)
    kk = order.shape[1]
    feats = np.concatenate([
        p_k / scale, v_k / vmax[:, None, None], d_k[..., None] / scale,
        t_cpa[..., None] / 5.0, d_cpa[..., None] / scale, np.ones((n, kk, 1)),
    ], axis=2)
    feats[~valid] = 0.0
    out[:, :kk] = feats
    return out.reshape(n, -1)
