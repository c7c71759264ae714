"""Guidance law: fly straight at the waypoint, slowing down as it gets close."""

from __future__ import annotations

import numpy as np

from server.control.base import FleetObservation


class GuidanceController:
    """Velocity = direction to the waypoint x min(speed limit, gain x distance).

    The proportional tail (``gain`` [1/s]) brings each vehicle to rest on its
    waypoint without overshoot; vertical speed is capped separately because
    multirotors climb and sink more slowly than they cruise.
    """

    def __init__(self, gain_per_s: float = 0.8, max_vertical_mps: float = 2.0) -> None:
        self.gain_per_s = gain_per_s
        self.max_vertical_mps = max_vertical_mps

    def setpoints(self, obs: FleetObservation) -> np.ndarray:
        error = obs.targets - obs.positions
        dist = np.linalg.norm(error, axis=1, keepdims=True)
        speed = np.minimum(obs.max_speed_mps[:, None], self.gain_per_s * dist)
        v = np.where(dist > 1e-9, error / np.maximum(dist, 1e-9) * speed, 0.0)
        v[:, 2] = np.clip(v[:, 2], -self.max_vertical_mps, self.max_vertical_mps)
        return v
