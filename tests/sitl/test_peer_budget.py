"""The per-peer inbound budget of a vehicle's endpoint, with no clock involved.

Without `new_step` no budget is refilled, so one peer's burst is all it gets:
what the flood test can only see when the machine is fast enough to out-send
the budget, this checks exactly.
"""

from __future__ import annotations

import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mavlink_endpoint import PEER_BURST, MavlinkEndpoint

SENT = 3 * PEER_BURST


def _read_all(endpoint: MavlinkEndpoint, expected: int, timeout_s: float = 10.0) -> int:
    """Poll until ``expected`` datagrams were read (bounded); returns how many were."""
    read, deadline = 0, time.monotonic() + timeout_s
    while read < expected and time.monotonic() < deadline:
        got = endpoint.poll()
        read += got
        if not got:
            time.sleep(0.005)
    return read


def test_a_peer_past_its_burst_is_dropped_and_counted_and_another_peer_is_not() -> None:
    endpoint = MavlinkEndpoint(1, ("127.0.0.1", 0), [])
    endpoint.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    heard: list[int] = []
    endpoint.handlers["HEARTBEAT"] = lambda msg, _addr: heard.append(msg.get_srcSystem())
    flooder, calm = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    try:
        for sysid, sock, count in ((77, flooder, SENT), (78, calm, 5)):
            mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
            packet = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
            for _ in range(count):
                sock.sendto(packet, endpoint.address)
        assert _read_all(endpoint, SENT + 5) == SENT + 5
        assert heard.count(77) == PEER_BURST
        assert heard.count(78) == 5
        assert endpoint.stats.dropped == SENT - PEER_BURST
    finally:
        flooder.close()
        calm.close()
        endpoint.sock.close()
