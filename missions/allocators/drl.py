"""``drl`` and ``gmp_drl``: the learned allocators, a trained Q-network's rollout.

Both load weights shipped in :mod:`missions.trained` (``drl.pt`` / ``gmp_drl.pt``
with a metadata file beside each that states how they were trained, see
``swarmlink train allocator``), trained on a mix of scales by
:mod:`missions.allocators.dqn_train`; ``gmp_drl`` with the game priors, ``drl``
without, so the comparison isolates what the priors do. Planning is one
forward pass per task through the MDP of :mod:`missions.allocators.mdp`, so
any fleet size works and the result is the same for any seed.

Beyond the paper, the network is decoded by :func:`missions.allocators.inference.decode`
(training is untouched): the greedy choice with a look-ahead that keeps
later tasks doable, a repair by ejection chains of what is still undone
(``Plan.info["repaired"]`` names the tasks it placed), and up to a few
re-decodings that decide the stranded tasks first. Tasks still undone are
listed in ``Plan.info["undone"]`` with their reasons.
A time limit, when given, bounds the decoding (from the network's loading on):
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
    from missions.allocators.dqn import load_network  # torch loads on first use
    from missions.allocators.inference import decode

    net = load_network(weights_dir() / f"{name}.pt")
    deadline = Deadline(time_limit_s, default_s=math.inf)  # from here: loading torch is start-up
    problem = Problem(mission)
    routes, undone, repaired = decode(net, problem, deadline)
    info: dict[str, float | int | str | bool] = {"model": name, "undone_count": len(undone),
                                                 "repaired_count": len(repaired)}
    if repaired:
        info["repaired"] = ", ".join(problem.specs[j].id for j in repaired)
    if deadline.timed_out():
        info["limit_hit"] = True
    if undone:
        info["undone"] = "; ".join(f"{problem.specs[j].id}: {why}"
                                   for j, why in sorted(undone.items()))
    return Allocation(problem.to_assignment(routes), info)


@register("drl")
def drl(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None) -> Allocation:
    """Plain DQN (no priors): the shipped weights, decoded with look-ahead and repair."""
    return plan_with(mission, "drl", time_limit_s)


@register("gmp_drl+lns")
def gmp_drl_lns(mission: Mission, *, seed: int = 0, time_limit_s: float | None = None,
                iterations: int | None = None) -> Allocation:
    """``lns`` started from the GMP-DRL network's plain rollout instead of the game's equilibria.

    The plain rollout, not :func:`missions.allocators.inference.decode`: the
    search completes the plan itself, and it ended about 1 % lower on
    ``U + alpha + beta`` from the decoded (complete, lower-utility) start.
    """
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
    """GMP-DRL (DQN with the game priors): the shipped weights, decoded with look-ahead."""
    return plan_with(mission, "gmp_drl", time_limit_s)
