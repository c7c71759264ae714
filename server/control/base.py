"""The controller interface the executor calls once per control tick."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class FleetObservation:
    """The state of every flying vehicle at one tick (row i = vehicle i). ENU, SI units."""

    positions: np.ndarray
    """(N, 3) positions [m]."""
    velocities: np.ndarray
    """(N, 3) velocities [m/s]."""
    targets: np.ndarray
    """(N, 3) current waypoint of each vehicle [m]."""
    max_speed_mps: np.ndarray
    """(N,) speed limit of each vehicle [m/s]."""


class Controller(Protocol):
    """Anything that maps a fleet observation to per-vehicle velocity setpoints."""

    def setpoints(self, obs: FleetObservation) -> np.ndarray:
        """(N, 3) velocity setpoints [m/s; ENU], one batched evaluation for the fleet."""
        ...
