"""RTL to the nearest rally point (RALLY_LIMIT_KM, RALLY_INCL_HOME), uploaded over MAVLink."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.autopilot import Target
from sitl.copter import LandedState, Mode, Result
from sitl.fleet import DEFAULT_HOME
from sitl.frames import enu_to_geodetic
from sitl.mission import MissionItem
from sitl.rally import rally_points, rtl_destination
from tests.sitl.conftest import RunningFleet
from tests.sitl.sim_harness import Sim
from tests.sitl.test_mission import REL, upload

RALLY = M.MAV_MISSION_TYPE_RALLY
HOME = (0.0, 0.0, 0.0)


def rally_item(seq: int, east: float, north: float, alt: float) -> MissionItem:
    """A rally point `east`/`north` metres from the fleet's origin, `alt` above home."""
    lat, lon, _ = enu_to_geodetic(east, north, 0.0, DEFAULT_HOME)
    return MissionItem(seq, REL, M.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0, round(lat * 1e7),
                       round(lon * 1e7), alt, RALLY)  # fmt: skip


@pytest.mark.parametrize(
    ("here", "rally", "limit_km", "incl_home", "expected"),
    [
        ((100.0, 0.0, 5.0), [(120.0, 0.0, 8.0), (60.0, 0.0, 9.0)], 0.3, True, (120.0, 0.0, 8.0)),
        ((70.0, 0.0, 5.0), [(120.0, 0.0, 8.0), (60.0, 0.0, 9.0)], 0.3, True, (60.0, 0.0, 9.0)),
        # home nearer than every rally point: home, unless home is not a landing place
        ((10.0, 0.0, 5.0), [(120.0, 0.0, 8.0)], 0.3, True, HOME),
        ((10.0, 0.0, 5.0), [(120.0, 0.0, 8.0)], 0.3, False, (120.0, 0.0, 8.0)),
        # every rally point beyond RALLY_LIMIT_KM: home; 0 removes the limit
        ((900.0, 0.0, 5.0), [(1300.0, 0.0, 8.0)], 0.3, True, HOME),
        ((900.0, 0.0, 5.0), [(1300.0, 0.0, 8.0)], 0.0, True, (1300.0, 0.0, 8.0)),
        ((900.0, 0.0, 5.0), [], 0.0, False, HOME),
    ],
)  # fmt: skip
def test_rtl_destination_follows_ardupilots_rules(
    here: tuple, rally: list, limit_km: float, incl_home: bool, expected: tuple
) -> None:
    assert rtl_destination(here, HOME, rally, limit_km, incl_home) == expected


def test_rally_altitudes_are_above_home() -> None:
    home = (5.0, 5.0, 2.0)
    assert rtl_destination((50.0, 0.0, 9.0), home, [(60.0, 0.0, 8.0)], 0.3, True) == (
        60.0, 0.0, 10.0)  # fmt: skip


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim(spawn=(0.0, 0.0, 0.0))
    yield s
    s.close()


def test_rtl_lands_at_the_nearest_rally_point(sim: Sim) -> None:
    c = sim.copter
    c.rally_points = rally_points([rally_item(0, 60.0, 10.0, 20.0), rally_item(1, -40.0, 0.0, 0.0)],
                                  DEFAULT_HOME)  # fmt: skip
    sim.airborne(5.0)
    c.set_guided_target(Target(position=(45.0, 10.0, 5.0)))
    sim.run_until(lambda: math.dist(sim.v.state.position, (45.0, 10.0, 5.0)) < 0.5, 40.0)
    assert c.set_mode(Mode.RTL) is Result.ACCEPTED
    top = 0.0
    while c.armed:
        assert sim.t < 150.0, "RTL did not land"
        sim.run(0.1)
        top = max(top, sim.v.state.z)
    assert math.dist(sim.v.state.position[:2], (60.0, 10.0)) < 0.5
    assert c.landed is LandedState.ON_GROUND and not c.crashed
    assert top > 19.5  # the return flew at the rally point's 20 m, above RTL_ALT's 15 m
    assert c.home_enu[:2] == pytest.approx((0.0, 0.0), abs=0.2)  # home itself did not move


def test_rtl_goes_home_when_home_is_nearer(sim: Sim) -> None:
    c = sim.copter
    c.rally_points = rally_points([rally_item(0, 60.0, 0.0, 0.0)], DEFAULT_HOME)
    sim.airborne(4.0)
    c.set_guided_target(Target(position=(20.0, 0.0, 4.0)))
    sim.run_until(lambda: math.dist(sim.v.state.position, (20.0, 0.0, 4.0)) < 0.5, 30.0)
    assert c.set_mode(Mode.RTL) is Result.ACCEPTED
    sim.run_until(lambda: not c.armed, 120.0)
    assert math.dist(sim.v.state.position[:2], (0.0, 0.0)) < 0.5


def test_uploaded_rally_points_reach_the_vehicle(running: RunningFleet) -> None:
    peer, addr = running.peer, running.addr(1)
    copter = running.fleet.vehicles[0].copter
    items = [rally_item(0, 30.0, 40.0, 20.0), rally_item(1, -10.0, 5.0, 0.0)]
    assert upload(peer, addr, 1, items, RALLY) == M.MAV_MISSION_ACCEPTED
    got = copter.rally_points
    assert [p[:2] for p in got] == [pytest.approx((30.0, 40.0), abs=0.05),
                                    pytest.approx((-10.0, 5.0), abs=0.05)]  # fmt: skip
    assert [p[2] for p in got] == [20.0, 0.0]
    assert copter.params["RALLY_TOTAL"] == 2
    peer.send(peer.mav.mission_clear_all_encode(1, 1, RALLY), addr)
    assert peer.wait_for("MISSION_ACK", 1).type == M.MAV_MISSION_ACCEPTED
    assert copter.rally_points == [] and copter.params["RALLY_TOTAL"] == 0
