"""Commands to a vehicle: late ACKs, ACKs meant for other peers, slow vehicle clocks.

The commander runs on the app's own event loop (through the test client's
portal), against a loopback fake vehicle with fault knobs.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.mavlink.commands import Commander, CommandError
from server.settings import Settings
from tests.server.conftest import wait_until
from tests.server.fake_vehicle import FakeVehicle

TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF
ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM


@pytest.fixture
def vehicle(settings: Settings, request: pytest.FixtureRequest) -> Iterator[FakeVehicle]:
    port = int(settings.mavlink[0].rsplit(":", 1)[1])
    v = FakeVehicle(1, ("127.0.0.1", port), (0.0, 0.0, 0.0), time_scale=request.param)
    v.start()
    yield v
    v.stop()


def _commander(client: TestClient) -> Commander:
    wait_until(
        lambda: any(v["position"] for v in client.get("/api/v1/vehicles").json()),
        10,
        "vehicle 1 to report a position",
    )
    return client.app.state.service.commander  # type: ignore[no-any-return]


@pytest.mark.parametrize("vehicle", [10.0], indirect=True)
def test_a_late_takeoff_ack_is_not_retried_into_a_rejection(
    client: TestClient, settings: Settings, vehicle: FakeVehicle
) -> None:
    """The symptom at 20 vehicles: the take-off's ACK comes after the wait; the vehicle climbs."""
    vehicle.ack_delay_s[TAKEOFF] = 4 * settings.command_timeout_s
    commander = _commander(client)
    client.portal.call(commander.set_mode, 1, "GUIDED")
    client.portal.call(commander.arm, 1)
    client.portal.call(commander.takeoff, 1, 10.0)
    assert vehicle.phase in ("takeoff", "air")
    assert vehicle.commands.count(TAKEOFF) == 1, vehicle.commands


@pytest.mark.parametrize("vehicle", [0.25], indirect=True)
def test_a_slow_vehicle_clock_is_waited_for(
    client: TestClient, settings: Settings, vehicle: FakeVehicle
) -> None:
    """At a quarter of real time, an ACK two wall timeouts late is under one vehicle timeout."""
    vehicle.ack_delay_s[ARM] = 2 * settings.command_timeout_s
    commander = _commander(client)
    client.portal.call(commander.arm, 1)
    assert vehicle.armed
    assert vehicle.commands.count(ARM) == 1, vehicle.commands


@pytest.mark.parametrize("vehicle", [10.0], indirect=True)
def test_an_ack_addressed_to_another_peer_does_not_count(
    client: TestClient, vehicle: FakeVehicle
) -> None:
    vehicle.refuse_arm = True
    vehicle.foreign_acks = True  # ACCEPTED to a ground station, then DENIED to us
    commander = _commander(client)
    with pytest.raises(CommandError, match="DENIED"):
        client.portal.call(commander.arm, 1)
    assert not vehicle.armed
