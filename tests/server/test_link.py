"""The server's MAVLink link survives malformed and foreign packets."""

from __future__ import annotations

import socket

import pytest
from fastapi.testclient import TestClient
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.mavlink.link import Endpoint
from tests.server.conftest import open_client, wait_until


def test_connection_strings() -> None:
    assert Endpoint.parse("udpin:0.0.0.0:14540") == Endpoint("udpin", "0.0.0.0", 14540)
    assert Endpoint.parse("udpout:127.0.0.1:14581").mode == "udpout"
    for bad in ("tcp:1.2.3.4", "udpin:host", "udpin:h:notaport", "serial:/dev/ttyUSB0:57600"):
        with pytest.raises(ValueError, match="connection string"):
            Endpoint.parse(bad)


def test_garbage_and_gcs_heartbeats_do_not_break_discovery(
    client: TestClient, settings, fleet
) -> None:
    port = int(settings.mavlink[0].rsplit(":", 1)[1])
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for junk in (b"", b"\x00" * 50, b"\xfd\xff" + bytes(range(200)), b"\xfe\x09garbage"):
            s.sendto(junk, ("127.0.0.1", port))
        hb = gcs.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        s.sendto(hb.pack(gcs), ("127.0.0.1", port))
    fleet(1)
    wait_until(
        lambda: [v["id"] for v in client.get("/api/v1/vehicles").json()] == [1],
        10,
        "vehicle 1 alone to be discovered",
    )
    stats = client.app.state.link.stats
    assert stats["rejected"] >= 1 and stats["accepted"] >= 1


def test_tlog_replays_with_pymavlink(settings, fleet) -> None:
    from pymavlink import mavutil

    with open_client(settings) as client:
        fleet(1)
        wait_until(lambda: len(client.get("/api/v1/vehicles").json()) == 1, 10, "vehicle 1")
        wait_until(
            lambda: client.get("/api/v1/vehicles").json()[0]["position"] is not None,
            10,
            "a position",
        )
    (path,) = (settings.data_dir / "tlogs").glob("*.tlog")
    replay = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    kinds = set()
    while (msg := replay.recv_match()) is not None:
        kinds.add((msg.get_type(), msg.get_srcSystem()))
    assert {("HEARTBEAT", 1), ("LOCAL_POSITION_NED", 1)} <= kinds


def test_a_truncated_packet_does_not_swallow_the_next_datagram(
    client: TestClient, settings
) -> None:
    """A UDP datagram holds whole packets: bytes cut off at its end are dropped, not kept."""
    port = int(settings.mavlink[0].rsplit(":", 1)[1])
    mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    beat = mav.heartbeat_encode(
        mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4
    ).pack(mav)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(beat[: len(beat) // 2], ("127.0.0.1", port))  # half a packet
        s.sendto(beat, ("127.0.0.1", port))  # then a whole one, from the same address
        wait_until(lambda: 7 in client.app.state.registry.vehicles, 5, "vehicle 7")  # type: ignore[attr-defined]
    assert client.app.state.link.stats["rejected"] >= 1  # type: ignore[attr-defined]
