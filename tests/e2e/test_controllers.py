"""Controllers flown through the real server over MAVLink: the example mission and crossings.

The crossing mission sends six vehicles in a row each to the point mirrored
across the row, so every path crosses every other near the middle: the
guidance law alone (``guidance-unfiltered``: the safety filter off) flies them
through each other; behind the safety filter, on by default, every controller
keeps them apart.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

import missions
from tests.e2e.conftest import Stack
from tests.e2e.test_waypoint_mission import fly, fly_to_the_end

EXAMPLES = Path(missions.__file__).parent / "examples"


@pytest.fixture
def controller(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """The server's controller, set through its environment before the stack starts."""
    name = getattr(request, "param", "ppo")
    monkeypatch.setenv("SWARMLINK_CONTROLLER", name.removesuffix(UNFILTERED))
    if name.endswith(UNFILTERED):
        monkeypatch.setenv("SWARMLINK_SAFETY_FILTER", "false")
    yield name


UNFILTERED = "-unfiltered"
"""A controller name with this suffix flies with the safety filter off."""


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["orca", "ppo"], indirect=True)
def test_example_mission(controller: str, stack: Stack) -> None:
    """The default controller (the shipped policy) and ORCA keep every pair apart."""
    mission = json.loads((EXAMPLES / "waypoints_6x20.json").read_text())
    with stack.client(10) as client:
        view = fly(stack, client, mission)
    results = view["results"]
    assert results["controller"] == controller and results["tasks_done"] == 20
    assert results["near_miss_m"] == 1.5 and results["min_separation_m"] is not None
    assert results["near_misses"] == 0, results
    assert results["min_separation_m"] >= 1.5, results


CROSSING_SPEEDUP = 4.0
"""The crossing flies at 4x, not the stack's 10x: the server steers from telemetry that is
late by its own scheduling delay times the speed-up, and ORCA's 0.5 m margin over the
near-miss distance is 0.1 s at 5 m/s. At 10x, with both cores busy elsewhere, a 10 ms
delay of the server process was a 0.5 m error and one pair came inside 1.5 m."""


@pytest.mark.slow
@pytest.mark.parametrize("stack", [(6, CROSSING_SPEEDUP)], indirect=True)
@pytest.mark.parametrize("controller", ["orca", "guidance", "ppo", "guidance-unfiltered"],
                         indirect=True)
def test_crossing_paths(controller: str, stack: Stack) -> None:
    """Behind the filter every controller finishes the crossing apart (guidance only because
    the filter acts); guidance without it flies vehicles into each other.

    Without avoidance the paths meet: vehicles that touch are crashed by the SITL
    (disarmed), and the server reports them lost and the mission failed.
    """
    mission = json.loads((EXAMPLES / "crossing_6.json").read_text())
    with stack.client(10) as client:
        view = fly_to_the_end(stack, client, mission)
    results = view["results"]
    assert results["controller"] == controller.removesuffix(UNFILTERED), results
    if controller.endswith(UNFILTERED):
        assert results["safety_filter"] == {"on": False}, results
        assert results["near_misses"] > 0, results
        lost = {k: v["detail"] for k, v in view["progress"]["vehicles"].items()
                if v["phase"] == "lost"}  # fmt: skip
        if view["status"] != "completed":
            assert view["status"] == "failed" and lost, (view["progress"], stack.logs())
            assert results["tasks_done"] < 6
        return
    assert view["status"] == "completed", (view["progress"], stack.logs())
    assert results["tasks_done"] == 6
    assert results["near_misses"] == 0, results
    assert results["min_separation_m"] >= results["near_miss_m"], results
    if controller == "guidance":
        assert results["safety_filter"]["ticks_changed"] > 0, results
