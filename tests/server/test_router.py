"""The ground-station router over real loopback UDP: fake vehicles, a pymavlink ground station."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.mavlink import router as router_module
from server.settings import Settings
from tests.server.conftest import free_udp_port, open_client, wait_until
from tests.server.fake_vehicle import LOITER, FakeVehicle

Message = mavlink2.MAVLink_message


class Gcs:
    """A ground station that connects to the router's udpin port (as MAVProxy's udpout does)."""

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.addr = ("127.0.0.1", port)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.parser = mavlink2.MAVLink(None)
        self.parser.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.heard: list[Message] = []

    def send(self, msg: Message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(
            mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0
        ))  # fmt: skip

    def wait_for(self, check: Callable[[Message], bool], timeout_s: float, what: str) -> Message:
        """Heartbeat twice a second and read until a message passes ``check`` (bounded)."""
        deadline = time.monotonic() + timeout_s
        next_beat = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() >= next_beat:
                self.heartbeat()
                next_beat = time.monotonic() + 0.5
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            for msg in self.parser.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.heard.append(msg)
                if check(msg):
                    return msg
        raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def routed(settings: Settings) -> Iterator[tuple[TestClient, int]]:
    port = free_udp_port()
    with open_client(settings.model_copy(update={"gcs_router": [f"udpin:127.0.0.1:{port}"]})) as c:
        yield c, port


def _beats(gcs: Gcs) -> set[tuple[int, int]]:
    return {(m.get_srcSystem(), m.get_srcComponent()) for m in gcs.heard
            if m.get_type() == "HEARTBEAT"}  # fmt: skip


def test_a_ground_station_sees_the_fleet_and_the_server_and_commands_one_vehicle(
    routed: tuple[TestClient, int], fleet: Callable[[int], list[FakeVehicle]]
) -> None:
    client, port = routed
    vehicles = fleet(2)
    gcs = Gcs(port)
    try:
        want = {(1, 1), (2, 1), (250, 191)}
        gcs.wait_for(lambda m: want <= _beats(gcs), 10, f"heartbeats of {want}")
        server_beat = next(m for m in gcs.heard if m.get_srcSystem() == 250
                           and m.get_type() == "HEARTBEAT")  # fmt: skip
        assert server_beat.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER

        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"FS_GCS_TIMEOUT", -1))
        value = gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 1,
                             5, "vehicle 1's PARAM_VALUE")  # fmt: skip
        assert value.param_id == "FS_GCS_TIMEOUT" and value.param_value == 5.0

        gcs.send(gcs.mav.command_long_encode(
            2, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER, 0, 0, 0, 0, 0,
        ))  # fmt: skip
        ack = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == 2,
                           5, "vehicle 2's COMMAND_ACK")  # fmt: skip
        assert (ack.target_system, ack.target_component) == (255, 190)
        assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
        assert vehicles[1].mode == LOITER
        assert mavlink2.MAV_CMD_DO_SET_MODE not in vehicles[0].commands  # only the target
        wait_until(lambda: client.get("/api/v1/vehicles").json()[1]["mode"] == "LOITER", 5,
                   "the server to see vehicle 2 in LOITER on its own link")  # fmt: skip

        gcs.send(gcs.mav.command_long_encode(
            250, 191, mavlink2.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0
        ))  # fmt: skip
        ack = gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == 250,
                           5, "the server's own COMMAND_ACK")  # fmt: skip
        assert ack.result == mavlink2.MAV_RESULT_UNSUPPORTED
    finally:
        gcs.close()
    stats = client.app.state.router.stats  # type: ignore[attr-defined]
    assert stats["to_vehicles"] >= 3 and stats["to_gcs"] >= 3 and stats["to_server"] == 1


def test_the_router_drops_garbage_spoofs_and_strays_and_caps_its_peers(
    routed: tuple[TestClient, int],
    fleet: Callable[[int], list[FakeVehicle]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(router_module, "MAX_GCS_PEERS", 3)
    client, port = routed
    router = client.app.state.router  # type: ignore[attr-defined]
    fleet(1)
    wait_until(lambda: 1 in router.registry.vehicles, 10, "vehicle 1 on the server's link")
    gcs = Gcs(port)
    spoof = Gcs(port, sysid=250)
    extras = [Gcs(port, sysid=200 + k) for k in range(5)]
    try:
        for junk in (b"", b"\x00" * 40, b"\xfd\xff" + bytes(range(120)), b"\xfe\x09garbage"):
            gcs.sock.sendto(junk, gcs.addr)
        spoof.heartbeat()
        gcs.send(gcs.mav.command_long_encode(77, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1, 5,
                                             0, 0, 0, 0, 0))  # fmt: skip
        for extra in extras:
            extra.heartbeat()
        counts = ("peers_forgotten", "spoofed", "unroutable", "rejected")
        # the extras' heartbeats arrive one by one: wait for the last of them to be counted
        wait_until(lambda: all(router.stats[k] for k in counts)
                   and router.stats["peers_forgotten"] >= 2, 5, f"counts of {counts}")
        assert router.stats["peers_forgotten"] >= 2 and len(router.peers) <= 3
        gcs.wait_for(lambda m: (1, 1) in _beats(gcs), 10, "vehicle 1 after all that")
    finally:
        for g in (gcs, spoof, *extras):
            g.close()


def test_a_udpout_ground_station_gets_the_fleet_without_heartbeating_and_each_packet_once(
    settings: Settings, fleet: Callable[[int], list[FakeVehicle]]
) -> None:
    """A listener that never sends (MAVProxy --out's habit) gets the fleet from the server's
    link; the vehicles send no second stream; a packet that also comes through the uplink
    (a ground station talked to that vehicle) is forwarded once."""
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(0.05)
    udpin = free_udp_port()
    routes = [f"udpout:127.0.0.1:{listener.getsockname()[1]}", f"udpin:127.0.0.1:{udpin}"]
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True

    def listen(seconds: float) -> list[Message]:
        heard: list[Message] = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                data = listener.recv(4096)
            except TimeoutError:
                continue
            heard += [m for m in parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
        return heard

    with open_client(settings.model_copy(update={"gcs_router": routes})) as client:
        router = client.app.state.router  # type: ignore[attr-defined]
        vehicles = fleet(2)
        gcs = Gcs(udpin)
        try:
            heard = listen(3.0)
            beats = {(m.get_srcSystem(), m.get_srcComponent()) for m in heard
                     if m.get_type() == "HEARTBEAT"}  # fmt: skip
            assert {(1, 1), (2, 1), (250, 191)} <= beats
            assert all(not v.peers for v in vehicles)  # no second stream was asked for
            gcs.send(gcs.mav.param_request_read_encode(1, 1, b"FS_GCS_TIMEOUT", -1))
            gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE", 5, "vehicle 1's PARAM_VALUE")
            wait_until(lambda: bool(vehicles[0].peers), 5, "vehicle 1 to learn the uplink")
            heard = listen(2.0)
        finally:
            gcs.close()
            listener.close()
        keys = [(m.get_srcSystem(), m.get_seq(), m.get_msgId()) for m in heard
                if m.get_srcSystem() == 1]  # fmt: skip
        assert len(keys) > 20
        # both copies arrived, one was forwarded (sequence numbers wrap at 256: look back 100)
        assert not [k for i, k in enumerate(keys) if k in keys[max(0, i - 100) : i]]
        assert router.stats["duplicates"] > 0
