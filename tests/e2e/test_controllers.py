"""Controllers flown through the real server over MAVLink: the shipped PPO policy and crossings.

The crossing mission sends six vehicles in a row each to the point mirrored
across the row, so every path crosses every other near the middle: the
guidance law flies them through each other, ORCA keeps them apart.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

import missions
from tests.e2e.conftest import Stack
from tests.e2e.test_waypoint_mission import fly

EXAMPLES = Path(missions.__file__).parent / "examples"
BOX_SIDE_M = 0.4
"""Side of the 1.5 kg quad's square collision box [m]."""


@pytest.fixture
def controller(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The server's controller, set through its environment before the stack starts."""
    name = getattr(request, "param", "ppo")
    monkeypatch.setenv("SWARMLINK_CONTROLLER", name)
    yield name


@pytest.mark.slow
def test_example_mission_with_the_shipped_policy(controller: str, stack: Stack) -> None:
    mission = json.loads((EXAMPLES / "waypoints_6x20.json").read_text())
    with httpx.Client(base_url=stack.base, timeout=10) as client:
        view = fly(stack, client, mission)
    results = view["results"]
    assert results["controller"] == "ppo"
    assert results["tasks_done"] == 20
    # No collision: two of the quads' 0.4 m collision boxes overlap, whatever their
    # headings, once their centres are closer than the box side. The shipped policy does
    # not reach ORCA's separation here: it has come within 0.54 m (near-misses are
    # reported, not required to be zero; see benchmarks/controller).
    assert results["min_separation_m"] > BOX_SIDE_M, results
    assert results["near_misses"] is not None and results["near_miss_m"] == 1.5


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["orca", "guidance", "ppo"], indirect=True)
def test_crossing_paths(controller: str, stack: Stack) -> None:
    """Every controller finishes the crossing; ORCA keeps the vehicles apart, guidance does not.

    The shipped PPO policy is only held to finishing here: on this row crossing it
    still comes closer than the near-miss distance (see benchmarks/controller).
    """
    mission = json.loads((EXAMPLES / "crossing_6.json").read_text())
    with httpx.Client(base_url=stack.base, timeout=10) as client:
        view = fly(stack, client, mission)
    results = view["results"]
    assert results["controller"] == controller and results["tasks_done"] == 6
    if controller == "orca":
        assert results["near_misses"] == 0, results
        assert results["min_separation_m"] >= results["near_miss_m"], results
    elif controller == "guidance":
        # The yardstick: without avoidance these paths do meet.
        assert results["near_misses"] > 0, results
