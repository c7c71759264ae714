"""Each vehicle's port answers for its own vehicle only, unless the fleet relays (--relay-fleet)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.fleet import Fleet
from tests.sitl.conftest import start_fleet
from tests.sitl.mavlink_peer import MavlinkPeer

M = mavlink2
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _run(relay: bool) -> Iterator[tuple[Fleet, MavlinkPeer, MavlinkPeer]]:
    out, gcs = MavlinkPeer(sysid=200), MavlinkPeer(sysid=255)
    fleet = start_fleet(out, vehicles=3, relay=relay)
    thread = threading.Thread(target=fleet.run, daemon=True)
    thread.start()
    try:
        out.wait_for("HEARTBEAT", 3, timeout_s=10.0)
        yield fleet, out, gcs
    finally:
        fleet.stop()
        thread.join(10.0)
        fleet.close()
        out.close()
        gcs.close()


@pytest.fixture
def own() -> Iterator[tuple[Fleet, MavlinkPeer, MavlinkPeer]]:
    yield from _run(relay=False)


@pytest.fixture
def relayed() -> Iterator[tuple[Fleet, MavlinkPeer, MavlinkPeer]]:
    yield from _run(relay=True)


def _heard(peer: MavlinkPeer, seconds: float) -> set[int]:
    """System ids whose HEARTBEAT `peer` hears within `seconds` of wall time."""
    seen: set[int] = set()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        seen.update(m.get_srcSystem() for m in peer.recv_one() if m.get_type() == "HEARTBEAT")
    return seen


def _beat(peer: MavlinkPeer, addr: tuple[str, int]) -> None:
    hb = peer.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    peer.send(hb, addr)


def test_a_port_answers_only_for_its_own_vehicle(
    own: tuple[Fleet, MavlinkPeer, MavlinkPeer],
) -> None:
    fleet, out, gcs = own
    port1 = ("127.0.0.1", fleet.config.base_port + 1)
    _beat(gcs, port1)
    assert _heard(gcs, 1.5) == {1}  # vehicle 1 learned the ground station; 2 and 3 did not
    with pytest.raises(TimeoutError):  # vehicle 2 is not reachable through vehicle 1's port
        gcs.command(port1, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_GUIDED, timeout_s=1.0)
    assert fleet.links[0].endpoint.stats.filtered >= 1
    assert fleet.links[1].vehicle.copter.mode.name == "STABILIZE"
    port2 = ("127.0.0.1", fleet.config.base_port + 2)  # its own port answers
    assert gcs.command(port2, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_GUIDED) == 0


def test_relay_fleet_answers_for_every_vehicle(
    relayed: tuple[Fleet, MavlinkPeer, MavlinkPeer],
) -> None:
    fleet, out, gcs = relayed
    port1 = ("127.0.0.1", fleet.config.base_port + 1)
    _beat(gcs, port1)
    assert _heard(gcs, 1.5) == {1, 2, 3}
    assert gcs.command(port1, 2, M.MAV_CMD_DO_SET_MODE, CUSTOM, M.COPTER_MODE_GUIDED) == 0
    stats = fleet.links[0].endpoint.stats
    deadline = time.monotonic() + 2.0  # counted just after the handler answered
    while stats.routed < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert stats.routed >= 1
