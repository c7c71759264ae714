"""Guidance law: fly straight at the waypoint, slowing down as it gets close."""

from __future__ import annotations

import numpy as np

from policies.base import FleetObservation


def guidance_velocity(
    obs: FleetObservation, gain_per_s: float = 0.8, max_vertical_mps: float = 2.0
) -> np.ndarray:
    """(N, 3) velocity toward each target: direction x min(speed limit, gain x distance).

    The proportional tail brings each vehicle to rest on its waypoint without
    overshoot; vertical speed is capped separately because multirotors climb
    and sink more slowly than they cruise. A vehicle without a target is told
    to stand still.
    """
    error = obs.targets - obs.positions
    dist = np.linalg.norm(error, axis=1, keepdims=True)
    speed = np.minimum(obs.max_speed_mps[:, None], gain_per_s * dist)
    v = np.where(dist > 1e-9, error / np.maximum(dist, 1e-9) * speed, 0.0)
    v[:, 2] = np.clip(v[:, 2], -max_vertical_mps, max_vertical_mps)
    v[~obs.target_mask()] = 0.0
    return v


class GuidanceController:
    """The straight-line guidance law; knows nothing of other vehicles."""

    name = "guidance"

    def __init__(self, gain_per_s: float = 0.8, max_vertical_mps: float = 2.0) -> None:
        self.gain_per_s = gain_per_s
        self.max_vertical_mps = max_vertical_mps

    def setpoints(self, obs: FleetObservation) -> np.ndarray:
        return guidance_velocity(obs, self.gain_per_s, self.max_vertical_mps)

    def reset(self) -> None:
        """Stateless: nothing to forget."""
