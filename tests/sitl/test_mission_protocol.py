"""The mission protocol's rules under retransmission, duplicates and interleaved clients."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mission import MissionStore
from sitl.mission_protocol import MissionProtocol
from tests.sitl.test_mission import MISSION, FakeWall, four_items, item

M = mavlink2
A, B = ("127.0.0.1", 1), ("127.0.0.1", 2)
FENCE = M.MAV_MISSION_TYPE_FENCE


class Harness:
    """One vehicle's protocol; what it sent, per peer, as (type, seq or result)."""

    def __init__(self) -> None:
        self.sent: list[tuple[tuple[str, int], str, int]] = []
        self.store = MissionStore()
        self.wall = FakeWall()
        self.proto = MissionProtocol(
            self.store, M.MAVLink(None, 1, 1), self._send,
            lambda: item(0, M.MAV_CMD_NAV_WAYPOINT), lambda _t: None, wall=self.wall,
        )  # fmt: skip
        self.gcs = {A: M.MAVLink(None, 255, 190), B: M.MAVLink(None, 254, 190)}

    def _send(self, msg: M.MAVLink_message, addr: tuple[str, int]) -> None:
        kind = msg.get_type()
        self.sent.append((addr, kind, msg.seq if kind == "MISSION_REQUEST_INT" else msg.type))

    def take(self) -> list[tuple[tuple[str, int], str, int]]:
        out, self.sent = self.sent, []
        return out

    def count(self, peer: tuple[str, int], n: int, kind: int = MISSION) -> None:
        self.proto.on_count(self.gcs[peer].mission_count_encode(1, 1, n, kind), peer)

    def item(self, peer: tuple[str, int], seq: int, kind: int = MISSION) -> None:
        msg = four_items()[seq].encode_int(self.gcs[peer], (1, 1))
        msg.mission_type = kind
        self.proto.on_item(msg, peer)


def test_a_repeated_count_asks_for_the_expected_item_instead_of_restarting() -> None:
    h = Harness()
    h.count(A, 5)
    h.item(A, 0)
    h.item(A, 1)
    h.take()
    h.count(A, 5)  # the uploader's count again (our first request crossed it)
    assert h.take() == [(A, "MISSION_REQUEST_INT", 2)]
    h.item(A, 1)  # a duplicate of a stored item: ignored
    assert h.take() == []
    for seq in (2, 3, 4):
        h.item(A, seq)
    assert h.take()[-1] == (A, "MISSION_ACK", M.MAV_MISSION_ACCEPTED)
    assert h.store.items(MISSION) == four_items()
    h.item(A, 4)  # the last item again: the ACK was lost
    assert h.take() == [(A, "MISSION_ACK", M.MAV_MISSION_ACCEPTED)]


def test_a_second_client_is_denied_while_an_upload_is_live_and_served_after() -> None:
    h = Harness()
    h.count(A, 5)
    h.item(A, 0)
    h.take()
    h.count(B, 3)
    h.item(B, 0)
    assert h.take() == [(B, "MISSION_ACK", M.MAV_MISSION_DENIED)] * 2
    for seq in range(1, 5):
        h.item(A, seq)
    assert h.take()[-1] == (A, "MISSION_ACK", M.MAV_MISSION_ACCEPTED)
    assert len(h.store.items(MISSION)) == 5
    h.count(B, 3)
    assert h.take() == [(B, "MISSION_REQUEST_INT", 0)]
    h.item(A, 4)  # A's last item again, after B began: not taken for B's
    assert h.take() == [(A, "MISSION_ACK", M.MAV_MISSION_DENIED)]


def test_lists_upload_on_their_own_and_an_ack_cancels() -> None:
    h = Harness()
    h.count(A, 5)
    h.item(A, 0)
    h.count(A, 2, FENCE)  # a fence upload does not end the mission upload
    h.take()
    h.item(A, 1)
    assert h.take() == [(A, "MISSION_REQUEST_INT", 2)]
    assert h.proto.uploading
    gcs = h.gcs[A]
    h.proto.on_ack(gcs.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, MISSION), A)
    h.proto.on_ack(gcs.mission_ack_encode(1, 1, M.MAV_MISSION_OPERATION_CANCELLED, FENCE), A)
    assert not h.proto.uploading
    assert h.store.items(MISSION) == []  # nothing half-uploaded was stored


def test_an_overdue_upload_is_asked_again_then_given_up_and_others_may_start() -> None:
    h = Harness()
    h.count(A, 5)
    h.take()
    for step in range(1, 6):
        h.wall.t = step * 1.01
        h.proto.service()
    assert h.take()[-1] == (A, "MISSION_ACK", M.MAV_MISSION_OPERATION_CANCELLED)
    h.count(B, 1)
    assert h.take() == [(B, "MISSION_REQUEST_INT", 0)]
