"""``drl`` and ``gmp_drl``: the learned allocators, a greedy rollout of a trained Q-network.

Both load weights shipped in :mod:`missions.trained` (``drl.pt`` / ``gmp_drl.pt``
with a metadata file beside each that states how they were trained, see
``swarmlink train allocator``), trained on a mix of scales by
:mod:`missions.allocators.dqn_train`; ``gmp_drl`` with the game priors, ``drl``
without, so the comparison isolates what the priors do. Planning is one
forward pass per task through the MDP of :mod:`missions.allocators.mdp`, so
any fleet size works and the result is the same for any seed. Tasks the mask
leaves undone are listed in ``Plan.info["undone"]`` with their reasons.
A time limit, when given, bounds the rollout (from the network's loading on):
what is left undecided is appended cheaply (``Plan.info["limit_hit"]``).

``SWARMLINK_ALLOCATOR_WEIGHTS`` (a directory) overrides where the weights are read.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from missions.allocators import Allocation, register
from missions.allocators.budget import Deadline
from missions.evaluate import Problem
from missions.model import Mission

ROLLOUT_SHARE = 0.5
"""Most of the budget ``gmp_drl+lns`` gives the network's rollout (large missions need it)."""
TRAINED = Path(__file__).resolve().parent.parent / "trained"
"""Where the shipped weights live."""


def weights_dir() -> Path:
    """The directory the weights are read from (the environment variable wins)."""
    return Path(os.environ.get("SWARMLINK_ALLOCATOR_WEIGHTS", TRAINED))


def plan_with(mission: Mission, name: str, time_limit_s: float | None = None) -> Allocation:
    """Plan ``mission`` with the shipped network called ``name`` (within ``time_limit_s``)."""
    from missions.allocators.dqn import load_network, rollout  # torch loads on first use

    net = load_network(weights_dir() / f"{name}.pt")
    deadline = Deadline(time_limit_s, default_s=math.inf)  # from here: loading torch is start-up
    problem = Problem(mission)
    routes, undone = rollout(net, problem, deadline)
    info: dict[str, float | int | str | bool] = {"model": name, "undone_count": len(undone)}
    if deadline.timed_out():
        info["limit_hit"] = True
    if undone:
        info["undone"] = "; ".join(f"{problem.specs[j].id}: {why}"
                                   for j, why in sorted(undone.items()))
    return Allocation(problem.to_assignment(routes), info)


@register("drl")
def drl(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None) -> Allocation:
    """Plain DQN (no priors), greedy rollout of the shipped weights."""
    return plan_with(mission, "drl", time_limit_s)


@register("gmp_drl+lns")
def gmp_drl_lns(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
                iterations: int | None = None) -> Allocation:
    """``lns`` started from the GMP-DRL network's plan instead of the game's equilibria."""
    from missions.allocators.dqn import load_network, rollout
    from missions.allocators.lns import improve

    net = load_network(weights_dir() / "gmp_drl.pt")
    deadline = Deadline(time_limit_s, default_s=5.0, iterations=iterations)
    problem = Problem(mission)
    first = deadline.share(ROLLOUT_SHARE)
    routes, _ = rollout(net, problem, first)
    deadline.consume(first)
    result = improve(problem, [routes], seed, deadline)
    start = problem.evaluate(routes)
    assert start is not None
    result.info["start_utility"] = start.utility
    return result


@register("gmp_drl")
def gmp_drl(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None
            ) -> Allocation:
    """GMP-DRL (DQN with the game priors), greedy rollout of the shipped weights."""
    return plan_with(mission, "gmp_drl", time_limit_s)
