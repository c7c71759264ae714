"""ArduCopter failsafes, one vehicle with real physics: GCS lost, battery, fence, disarm delay."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.autopilot import Target
from sitl.copter import CRASH_S, LandedState, Mode, Result
from sitl.fleet import DEFAULT_HOME
from sitl.frames import enu_to_geodetic
from sitl.geofence import breached, shapes
from sitl.mission import MissionItem
from sitl.physics import RigidState
from tests.sitl.sim_harness import Sim


@pytest.fixture
def sim() -> Iterator[Sim]:
    s = Sim()
    yield s
    s.close()


def heartbeats_from(sim: Sim, sysid: int) -> None:
    fs = sim.copter.failsafe
    sim.every = lambda t: fs.heartbeat(sysid, sim.copter.params["SYSID_MYGCS"], t)


def test_gcs_lost_rtl_and_land_at_home(sim: Sim) -> None:
    c = sim.copter
    c.params.set("FS_GCS_ENABLE", 1)
    heartbeats_from(sim, 255)
    sim.airborne(5.0)
    c.set_guided_target(Target(position=(23.0, 4.0, 5.0)))
    sim.run(8.0)
    assert c.mode is Mode.GUIDED and not c.failsafe.gcs
    sim.every = None  # the ground station stops
    lost_at = sim.t
    sim.run_until(lambda: c.mode is Mode.RTL, 8.0)
    assert sim.t - lost_at == pytest.approx(c.params["FS_GCS_TIMEOUT"], abs=0.15)
    assert c.failsafe.gcs and "GCS Failsafe" in sim.texts()
    sim.run_until(lambda: not c.armed, 90.0)
    assert c.landed is LandedState.ON_GROUND
    assert math.dist(sim.v.state.position, (3.0, 4.0, 0.0)) < 0.5


def test_gcs_failsafe_is_off_by_default(sim: Sim) -> None:
    c = sim.copter
    heartbeats_from(sim, 255)
    sim.airborne(3.0)
    sim.every = None
    sim.run(8.0)
    assert c.mode is Mode.GUIDED and not c.failsafe.gcs  # FS_GCS_ENABLE 0


def test_gcs_failsafe_counts_only_sysid_mygcs(sim: Sim) -> None:
    c = sim.copter
    c.params.set("FS_GCS_ENABLE", 5)
    c.params.set("SYSID_MYGCS", 250)
    heartbeats_from(sim, 255)  # not our ground station: never seen, so no failsafe either
    sim.airborne(3.0)
    sim.run(7.0)
    assert c.mode is Mode.GUIDED
    heartbeats_from(sim, 250)
    sim.run(2.0)
    sim.every = None
    sim.run(6.0)
    assert c.mode is Mode.LAND  # FS_GCS_ENABLE 5: land
    heartbeats_from(sim, 250)
    sim.run(0.5)
    assert not c.failsafe.gcs and "GCS Failsafe Cleared" in sim.texts()


def test_gcs_lost_on_the_ground_disarms(sim: Sim) -> None:
    c = sim.copter
    c.params.set("FS_GCS_ENABLE", 1)
    c.params.set("DISARM_DELAY", 0)
    heartbeats_from(sim, 255)
    assert c.set_mode(Mode.GUIDED) is Result.ACCEPTED and c.arm() is Result.ACCEPTED
    sim.run(1.0)
    sim.every = None
    sim.run(6.0)
    assert not c.armed and c.failsafe.gcs


def test_low_battery_warns_then_acts_when_configured(sim: Sim) -> None:
    c, b = sim.copter, sim.v.battery
    sim.airborne(4.0)
    b.consumed_mah = 0.93 * b.model.capacity_mah  # below 3.5 V a cell under load
    assert b.voltage_v < c.params["BATT_LOW_VOLT"]
    sim.run(c.params["BATT_LOW_TIMER"] - 1.0)
    assert c.failsafe.battery_level == 0  # not yet BATT_LOW_TIMER seconds low
    sim.run(1.5)
    assert c.failsafe.battery_level == 1 and c.mode is Mode.GUIDED  # BATT_FS_LOW_ACT 0: warn
    assert any(t.startswith("Battery 1 is low") for t in sim.texts())
    c.params.set("BATT_CRT_MAH", 0.1 * b.model.capacity_mah)
    c.params.set("BATT_FS_CRT_ACT", 1)
    sim.run(0.1)
    assert c.failsafe.battery_level == 2 and c.failsafe.emergency and c.mode is Mode.LAND
    sim.run_until(lambda: not c.armed, 30.0)
    assert c.arm() is Result.FAILED and "PreArm: Battery failsafe" in sim.texts()


def test_fence_breach_rtl_and_arming_outside_refused(sim: Sim) -> None:
    c = sim.copter
    c.params.set("FENCE_ENABLE", 1)
    c.params.set("FENCE_RADIUS", 30)
    c.params.set("FENCE_ALT_MAX", 12)
    sim.airborne(5.0)
    c.set_guided_target(Target(position=(43.0, 4.0, 5.0)))
    sim.run_until(lambda: c.mode is Mode.RTL, 20.0)
    assert 30.0 < math.dist(sim.v.state.position[:2], (3.0, 4.0)) < 33.0
    assert c.failsafe.fence_breached and any("Fence Breached" in t for t in sim.texts())
    sim.run_until(lambda: not c.armed, 90.0)
    c.params.set("FENCE_ENABLE", 0)
    sim.airborne(5.0)
    c.params.set("FENCE_ENABLE", 1)
    c.set_guided_target(Target(position=(3.0, 4.0, 16.0)))
    sim.run_until(lambda: c.mode is Mode.RTL, 20.0)
    assert 12.0 < sim.v.state.z < 14.0
    sim.run_until(lambda: not c.armed, 90.0)
    c.set_home((100.0, 0.0, 0.0))  # the vehicle is now 97 m from home, outside the fence
    c.set_mode(Mode.GUIDED)
    assert c.prearm_failure() == "PreArm: Fence: vehicle outside fence"


def test_disarm_delay_and_position_targets_never_time_out(sim: Sim) -> None:
    c = sim.copter
    assert c.params["DISARM_DELAY"] == 10
    c.set_mode(Mode.GUIDED)
    c.arm()
    sim.run(9.0)
    assert c.armed
    sim.run(1.5)
    assert not c.armed and "Disarming motors (landed)" in sim.texts()
    sim.airborne(4.0)
    c.set_guided_target(Target(position=(10.0, 4.0, 6.0)))
    sim.run(3.0 * c.params["GUID_TIMEOUT"])
    assert math.dist(sim.v.state.position, (10.0, 4.0, 6.0)) < 0.3


def test_crash_disarms_and_is_counted(sim: Sim) -> None:
    c = sim.copter
    sim.airborne(4.0)
    upside_down = RigidState()
    upside_down.z = 2.0
    upside_down.rot = [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0]
    t = sim.t
    while c.armed:
        assert sim.t - t < CRASH_S + 0.5
        c.update(upside_down, sim.t, 1.0 / 240.0)
        sim.t += 1.0 / 240.0
    assert c.crashed and c.crashes == 1 and "Crash: Disarming" in sim.texts()
    assert c.arm() is Result.FAILED


def test_batt_capacity_sets_the_reported_charge(sim: Sim) -> None:
    from sitl.telemetry import Telemetry

    tel = Telemetry(sim.v, DEFAULT_HOME, M.MAVLink(None, 1, 1))
    b = sim.v.battery
    b.consumed_mah = 0.25 * b.model.capacity_mah
    assert tel.sys_status().battery_remaining == 75
    sim.copter.params.set("BATT_CAPACITY", 0.5 * b.model.capacity_mah)
    assert tel.sys_status().battery_remaining == 50
    assert tel.battery_status().battery_remaining == 50


def _fence_item(seq: int, command: int, east: float, north: float, p1: float) -> MissionItem:
    lat, lon, _ = enu_to_geodetic(east, north, 0.0, DEFAULT_HOME)
    return MissionItem(seq, M.MAV_FRAME_GLOBAL, command, 0, 1, p1, 0, 0, 0, round(lat * 1e7),
                       round(lon * 1e7), 0.0, M.MAV_MISSION_TYPE_FENCE)  # fmt: skip


def square_fence(half: float) -> list[MissionItem]:
    v = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
    items = [_fence_item(i, v, e, n, 4) for i, (e, n) in enumerate(corners)]
    items.append(_fence_item(4, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 5.0, 5.0, 2.0))
    return items


def test_uploaded_fence_shapes() -> None:
    found = shapes(square_fence(10.0), DEFAULT_HOME)
    assert [s.inclusion for s in found] == [True, False] and len(found[0].vertices) == 4
    assert not breached(found, (0.0, 0.0)) and not breached(found, (9.5, -9.5))
    assert breached(found, (10.5, 0.0)) and breached(found, (0.0, -11.0))
    assert breached(found, (5.5, 5.5))  # inside the exclusion circle


def test_polygon_fence_breach_rtl() -> None:
    sim = Sim(spawn=(0.0, 0.0, 0.0))
    try:
        c = sim.copter
        c.failsafe.fence_shapes = shapes(square_fence(15.0), DEFAULT_HOME)
        c.params.set("FENCE_ENABLE", 1)
        c.params.set("FENCE_TYPE", M.FENCE_TYPE_POLYGON)
        sim.airborne(5.0)
        c.set_guided_target(Target(position=(-30.0, 0.0, 5.0)))
        sim.run_until(lambda: c.mode is Mode.RTL, 20.0)
        assert -16.5 < sim.v.state.x < -15.0 and any("polygon" in t for t in sim.texts())
    finally:
        sim.close()
