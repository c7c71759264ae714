"""Fixtures: a fleet on free loopback ports, run in a thread, and a MAVLink peer."""

from __future__ import annotations

import random
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from sitl.fleet import Fleet, FleetConfig, FleetError
from tests.sitl.mavlink_peer import MavlinkPeer


@dataclass
class RunningFleet:
    fleet: Fleet
    peer: MavlinkPeer

    def addr(self, sysid: int) -> tuple[str, int]:
        return ("127.0.0.1", self.fleet.config.base_port + sysid)


def start_fleet(peer: MavlinkPeer, **overrides: object) -> Fleet:
    """A fleet on a random free port range, sending to `peer` only."""
    rng = random.Random()
    for _ in range(20):
        cfg = FleetConfig(
            vehicles=2, speedup=8.0, base_port=rng.randrange(20000, 60000),
            outputs=[("127.0.0.1", peer.port)],
        )  # fmt: skip
        for key, value in overrides.items():
            setattr(cfg, key, value)
        try:
            return Fleet(cfg)
        except FleetError:
            continue
    raise RuntimeError("no free port range found")


@pytest.fixture
def running() -> Iterator[RunningFleet]:
    peer = MavlinkPeer()
    fleet = start_fleet(peer)
    thread = threading.Thread(target=fleet.run, name="sitl-fleet", daemon=True)
    thread.start()
    try:
        yield RunningFleet(fleet, peer)
    finally:
        fleet.stop()
        thread.join(timeout=10.0)
        fleet.close()
        peer.close()
        assert not thread.is_alive()
