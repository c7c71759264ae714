"""The MAVLink mission protocol on the vehicle's side: upload, download, clear, set current.

An upload (MISSION_COUNT, then one MISSION_REQUEST_INT per item, then
MISSION_ACK) is driven by the vehicle: a request that gets no item within
`timeout_s` of wall time is sent again, up to `retries` times, after which
the upload is cancelled with an ACK saying so. Each list (mission, fence,
rally) has its own upload, as in ArduPilot. The protocol stays exact under
retransmission, duplicates and several clients:

* a MISSION_COUNT repeated by the uploader (its first request crossed ours) is
  answered with the request for the item expected, not a restart; a different
  count from the uploader restarts the upload;
* an item already stored (a retransmission) is ignored, an item ahead of the one
  expected is answered by asking again for the expected one;
* another client's MISSION_COUNT while an upload is live is DENIED (ArduPilot's
  rule), as are its items; the uploader may cancel with a MISSION_ACK;
* the last item again after the upload finished is ACKed again (our ACK was lost).

Downloads are stateless: every MISSION_REQUEST(_INT) for a valid sequence number
is answered, so a ground station may retry as it likes, and several may
download at once. Empty lists answer a count of 0 at once.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sitl.mavlink_endpoint import Address, Message
from sitl.mission import MAX_ITEMS, MISSION_TYPES, MissionItem, MissionStore

logger = logging.getLogger(__name__)

M = mavlink2
Send = Callable[[Message, Address], None]


@dataclass
class _Upload:
    peer: Address
    target: tuple[int, int]
    mission_type: int
    items: list[MissionItem | None]
    asked_at: float
    tries: int = 0
    seq: int = 0
    done: list[int] = field(default_factory=list)


class MissionProtocol:
    """Serves one vehicle's missions, fences and rally points.

    Args:
        store: Where the lists live.
        mav: The vehicle's codec (encoders).
        send: Sends a message to one peer.
        home_item: Returns mission item 0 (the present home).
        on_change: Called after a list was replaced or cleared, with its type.
        timeout_s: Wall seconds to wait for an uploaded item before asking again.
        retries: Requests per item before an upload is cancelled.
        wall: Monotonic wall clock [s] (injectable for tests).
    """

    def __init__(
        self, store: MissionStore, mav: mavlink2.MAVLink, send: Send,
        home_item: Callable[[], MissionItem], on_change: Callable[[int], None],
        timeout_s: float = 1.0, retries: int = 5, wall: Callable[[], float] = time.monotonic,
    ) -> None:  # fmt: skip
        self.store = store
        self.mav = mav
        self.send = send
        self.home_item = home_item
        self.on_change = on_change
        self.timeout_s = timeout_s
        self.retries = retries
        self.wall = wall
        self._uploads: dict[int, _Upload] = {}
        """Live uploads by mission type."""
        self._finished: dict[int, tuple[Address, tuple[int, int], int]] = {}
        """Per mission type: the last finished upload's peer, sender and item count."""
        self.handlers: dict[str, Callable[[Message, Address], None]] = {
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": self.on_item,
            "MISSION_ITEM": self.on_item,
            "MISSION_REQUEST_LIST": self.on_request_list,
            "MISSION_REQUEST_INT": self.on_request,
            "MISSION_REQUEST": self.on_request,
            "MISSION_CLEAR_ALL": self.on_clear_all,
            "MISSION_ACK": self.on_ack,
        }

    @property
    def uploading(self) -> bool:
        """True while an upload is in progress."""
        return bool(self._uploads)

    def service(self) -> None:
        """Ask again for an overdue uploaded item, or give the upload up."""
        now = self.wall()
        for kind, up in list(self._uploads.items()):
            if now - up.asked_at < self.timeout_s:
                continue
            if up.tries >= self.retries:
                logger.info("mission upload from %s timed out at item %d", up.peer, up.seq)
                self._ack(up.peer, up.target, M.MAV_MISSION_OPERATION_CANCELLED, kind)
                del self._uploads[kind]
                continue
            self._request(up)

    def on_count(self, msg: Message, addr: Address) -> None:
        """MISSION_COUNT: a ground station starts an upload (0 clears the list)."""
        kind, count = msg.mission_type, msg.count
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind not in MISSION_TYPES:
            self._ack(addr, target, M.MAV_MISSION_UNSUPPORTED, kind)
            return
        up = self._uploads.get(kind)
        if up is not None and (up.peer, up.target) != (addr, target):
            logger.info("mission upload from %s denied: %s is uploading", addr, up.peer)
            self._ack(addr, target, M.MAV_MISSION_DENIED, kind)
            return
        if up is not None and count == len(up.items):
            self._request(up)  # the count again: our request crossed it, ask again
            return
        if count > MAX_ITEMS[kind]:
            self._ack(addr, target, M.MAV_MISSION_NO_SPACE, kind)
            return
        self._finished.pop(kind, None)
        if count == 0:
            self._uploads.pop(kind, None)
            self.store.clear(kind)
            self.on_change(kind)
            self._finished[kind] = (addr, target, 0)
            self._ack(addr, target, M.MAV_MISSION_ACCEPTED, kind)
            return
        up = self._uploads[kind] = _Upload(addr, target, kind, [None] * count, self.wall())
        self._request(up)

    def on_item(self, msg: Message, addr: Address) -> None:
        """MISSION_ITEM(_INT) during an upload."""
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        kind = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        up = self._uploads.get(kind)
        if up is None or (up.peer, up.target) != (addr, target):
            # The last item again: our ACK was lost, so say it again.
            done = self._finished.get(kind)
            again = done is not None and done[:2] == (addr, target) and done[2] == msg.seq + 1
            self._ack(addr, target, M.MAV_MISSION_ACCEPTED if again else M.MAV_MISSION_DENIED,
                      kind)  # fmt: skip
            return
        if msg.seq != up.seq:
            if msg.seq > up.seq:
                self._request(up)
            return  # an item already stored, sent again: nothing to do
        up.items[up.seq] = MissionItem.from_message(msg)
        up.seq, up.tries = up.seq + 1, 0
        if up.seq < len(up.items):
            self._request(up)
            return
        items = [item for item in up.items if item is not None]
        del self._uploads[kind]
        self._finished[kind] = (addr, target, len(items))
        self.store.replace(kind, items)
        self.on_change(kind)
        logger.info("%d items of mission type %d uploaded", len(items), kind)
        self._ack(addr, target, M.MAV_MISSION_ACCEPTED, kind)

    def on_ack(self, msg: Message, addr: Address) -> None:
        """MISSION_ACK: the end of a download (ignored), or the uploader cancelling."""
        kind = getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION)
        up = self._uploads.get(kind)
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is not None and (up.peer, up.target) == (addr, target):
            logger.info("mission upload from %s cancelled by it", addr)
            del self._uploads[kind]

    def on_request_list(self, msg: Message, addr: Address) -> None:
        """MISSION_REQUEST_LIST: a download starts with the count."""
        kind = msg.mission_type
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind not in MISSION_TYPES:
            self._ack(addr, target, M.MAV_MISSION_UNSUPPORTED, kind)
            return
        reply = self.mav.mission_count_encode(target[0], target[1], self.store.count(kind), kind)
        self.send(reply, addr)

    def on_request(self, msg: Message, addr: Address) -> None:
        """MISSION_REQUEST(_INT): one item of a download."""
        kind = msg.mission_type
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind not in MISSION_TYPES:
            self._ack(addr, target, M.MAV_MISSION_UNSUPPORTED, kind)
            return
        item = self.store.item(kind, msg.seq, self.home_item())
        if item is None:
            self._ack(addr, target, M.MAV_MISSION_INVALID_SEQUENCE, kind)
            return
        as_int = msg.get_type() == "MISSION_REQUEST_INT"
        encode = item.encode_int if as_int else item.encode_float
        self.send(encode(self.mav, target), addr)

    def on_clear_all(self, msg: Message, addr: Address) -> None:
        """MISSION_CLEAR_ALL: empty one list (or all of them)."""
        kind = msg.mission_type
        target = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind not in MISSION_TYPES and kind != M.MAV_MISSION_TYPE_ALL:
            self._ack(addr, target, M.MAV_MISSION_UNSUPPORTED, kind)
            return
        self.store.clear(kind)
        self.on_change(kind)
        self._ack(addr, target, M.MAV_MISSION_ACCEPTED, kind)

    def _request(self, up: _Upload) -> None:
        up.tries += 1
        up.asked_at = self.wall()
        msg = self.mav.mission_request_int_encode(up.target[0], up.target[1], up.seq,
                                                  up.mission_type)  # fmt: skip
        self.send(msg, up.peer)

    def _ack(self, addr: Address, target: tuple[int, int], result: int, kind: int) -> None:
        self.send(self.mav.mission_ack_encode(target[0], target[1], result, kind), addr)
