"""Every swarm controller, classical and learned, behind one interface.

The server picks a controller by name and calls it once per control tick
with the whole fleet (`policies.base.Controller`): ``ppo`` (the server's
default: the shipped PPO policy's learned correction to the guidance law,
trained behind the safety filter on fleets of up to 50), ``orca`` (guidance
corrected by reciprocal velocity obstacles), ``guidance`` (straight at the
waypoint) and ``ppo-shielded`` (the policy's set-points passed through ORCA
again). Whichever it is, the server passes its set-points through the safety
filter (`policies.safety`) before they leave.
Training, evaluation and benchmarks of them live here too; this package
imports `sitl` and `missions`, never `server`.
"""

from __future__ import annotations

from pathlib import Path

from policies.base import Controller, FleetObservation

CONTROLLERS = ("ppo", "orca", "guidance", "ppo-shielded")
"""Names `make_controller` knows, the server's default first."""

REPORT_ORDER = ("guidance", "orca", "ppo", "ppo-shielded")
"""The same names in the order reports list them: the baselines first."""

PPO_CONTROLLERS: dict[str, bool | None] = {"ppo": None, "ppo-shielded": True}
"""The learned controllers, and whether each passes its set-points through the ORCA shield
(None: as the policy file says, that is, as it was trained)."""

FILTER_SUFFIX = "+filter"
"""A controller name with this suffix flies behind the safety filter (`policies.safety`),
as every controller does in the server; evaluations report both."""

EVAL_CONTROLLERS = REPORT_ORDER + tuple(name + FILTER_SUFFIX for name in REPORT_ORDER)
"""Every row an evaluation can fly: each controller alone, then behind the filter."""

CONTROLLER_HELP = (
    "ppo = the shipped learned policy (a correction to the guidance law, trained behind the "
    "safety filter); orca = "
    "guidance corrected by reciprocal velocity obstacles; ppo-shielded = the same policy "
    "with its set-points passed through ORCA again; guidance = straight lines "
    "(see benchmarks/controller)"
)
"""What the names mean, for every command line that offers them."""

EVAL_CONTROLLER_HELP = CONTROLLER_HELP + "; NAME+filter = NAME behind the safety filter, as the " \
    "server flies it"
"""The same for the evaluations, which fly each controller alone and behind the filter."""


def make_controller(name: str, near_miss_m: float = 1.5,
                    policy: Path | str | None = None) -> Controller:
    """The controller called ``name``; ``near_miss_m`` is the airframe's near-miss distance.

    ``policy`` replaces the shipped PPO policy file. Raises ValueError for an
    unknown name, and `policies.ppo.PolicyFileError` when the PPO policy
    cannot be loaded. ``NAME+filter`` is NAME behind a `policies.safety.SafetyFilter`
    for the same near-miss distance.
    """
    if name.endswith(FILTER_SUFFIX):
        from policies.safety import filtered

        return filtered(make_controller(name.removesuffix(FILTER_SUFFIX), near_miss_m, policy),
                        near_miss_m)
    if name == "guidance":
        from policies.guidance import GuidanceController

        return GuidanceController()
    if name == "orca":
        from policies.orca import OrcaController

        return OrcaController.for_near_miss(near_miss_m)
    if name in PPO_CONTROLLERS:
        from policies.ppo import PPOController

        return PPOController(policy, near_miss_m=near_miss_m, shield=PPO_CONTROLLERS[name],
                             name=name)
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(EVAL_CONTROLLERS)}")


__all__ = ["CONTROLLERS", "CONTROLLER_HELP", "EVAL_CONTROLLERS", "EVAL_CONTROLLER_HELP",
           "FILTER_SUFFIX", "PPO_CONTROLLERS", "REPORT_ORDER", "Controller", "FleetObservation",
           "make_controller"]
