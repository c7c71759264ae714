"""Every swarm controller, classical and learned, behind one interface.

The server picks a controller by name and calls it once per control tick
with the whole fleet (`policies.base.Controller`): ``guidance`` (straight at
the waypoint), ``orca`` (guidance corrected by reciprocal velocity
obstacles, the server's default) and ``ppo`` (guidance plus the shipped PPO
policy's learned correction). Training, evaluation and benchmarks of them live
here too; this package imports `sitl` and `missions`, never `server`.
"""

from __future__ import annotations

from policies.base import Controller, FleetObservation

CONTROLLERS = ("orca", "ppo", "guidance")
"""Names `make_controller` knows, the server's default first: the learned policy does not
yet keep vehicles as far apart as ORCA (benchmarks/controller), so ORCA flies by default."""


def make_controller(name: str, near_miss_m: float = 1.5) -> Controller:
    """The controller called ``name``; ``near_miss_m`` is the airframe's near-miss distance.

    Raises ValueError for an unknown name, and `policies.ppo.PolicyFileError`
    when the PPO policy cannot be loaded.
    """
    if name == "guidance":
        from policies.guidance import GuidanceController

        return GuidanceController()
    if name == "orca":
        from policies.orca import OrcaController

        return OrcaController.for_near_miss(near_miss_m)
    if name == "ppo":
        from policies.ppo import PPOController

        return PPOController(near_miss_m=near_miss_m)
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}")


__all__ = ["CONTROLLERS", "Controller", "FleetObservation", "make_controller"]
