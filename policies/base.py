"""The controller interface: one batched call turns the fleet's state into velocity setpoints.

Every controller, classical or learned, sees the same `FleetObservation` and
returns one velocity setpoint per row. The server fills the observation from
MAVLink telemetry; the training environment and the evaluation harness fill
it from the in-process simulation, so a controller cannot tell them apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

NEAR_MISS_M = {"quad": 1.5, "nano": 0.3}
"""Default near-miss distance per airframe [m, centre to centre]."""


def _zeros3(n: int) -> np.ndarray:
    return np.zeros((n, 3))


@dataclass(frozen=True)
class FleetObservation:
    """The state of every controlled vehicle at one tick (row i = vehicle i). ENU, SI units.

    Only ``positions``, ``velocities``, ``targets`` and ``max_speed_mps`` are
    required; the rest default to neutral values so that a minimal caller
    (a test, a classical controller's user) need not invent them.
    """

    positions: np.ndarray
    """(N, 3) positions [m; ENU]."""
    velocities: np.ndarray
    """(N, 3) velocities [m/s; ENU]."""
    targets: np.ndarray
    """(N, 3) current waypoint of each vehicle [m; ENU]."""
    max_speed_mps: np.ndarray
    """(N,) horizontal speed limit of each vehicle [m/s]."""
    vehicle_ids: np.ndarray | None = None
    """(N,) stable ids (MAVLink system ids), so stateful controllers keep per-vehicle memory."""
    has_target: np.ndarray | None = None
    """(N,) whether the vehicle has a waypoint; without one it holds where it is."""
    attitudes: np.ndarray | None = None
    """(N, 3) roll, pitch, yaw [rad] of the FRD body in NED, as MAVLink ATTITUDE reports."""
    body_rates: np.ndarray | None = None
    """(N, 3) body rates [rad/s; FRD], as MAVLink ATTITUDE reports."""
    available: np.ndarray | None = None
    """(N,) waypoints (tasks) still free in the pool or mission."""
    completed: np.ndarray | None = None
    """(N,) waypoints (tasks) this vehicle has completed."""
    max_accel_mps2: np.ndarray | None = None
    """(N,) horizontal acceleration limit of each vehicle [m/s^2] (WPNAV_ACCEL, read from it)."""
    telemetry_age_s: np.ndarray | None = None
    """(N,) how old each vehicle's telemetry is at this tick [s, vehicle time]."""
    obstacle_positions: np.ndarray = field(default_factory=lambda: _zeros3(0))
    """(M, 3) other airborne vehicles that are not controlled this tick (taking off, landing)."""
    obstacle_velocities: np.ndarray = field(default_factory=lambda: _zeros3(0))
    """(M, 3) their velocities [m/s; ENU]."""

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def target_mask(self) -> np.ndarray:
        """(N,) bool: rows that have a waypoint."""
        if self.has_target is None:
            return np.ones(len(self), dtype=bool)
        return np.asarray(self.has_target, dtype=bool)

    def all_positions(self) -> np.ndarray:
        """(N + M, 3) controlled vehicles first, then obstacles."""
        return np.concatenate([self.positions, self.obstacle_positions.reshape(-1, 3)])

    def all_velocities(self) -> np.ndarray:
        """(N + M, 3) velocities in the order of `all_positions`."""
        return np.concatenate([self.velocities, self.obstacle_velocities.reshape(-1, 3)])


class Controller(Protocol):
    """Anything that maps a fleet observation to per-vehicle velocity setpoints."""

    name: str

    def setpoints(self, obs: FleetObservation) -> np.ndarray:
        """(N, 3) velocity setpoints [m/s; ENU], one batched evaluation for the fleet."""
        ...

    def reset(self) -> None:
        """Forget per-vehicle memory (a new mission or episode starts)."""
        ...
