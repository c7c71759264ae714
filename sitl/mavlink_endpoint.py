"""One vehicle's MAVLink 2 endpoint: a non-blocking UDP socket and a codec.

Outbound messages go to every peer: the configured outputs plus every
address that has sent a valid MAVLink packet (learned peers, bounded).
Inbound datagrams are parsed with pymavlink's generated codec and handed to
a table from message type name to handler. Malformed bytes, packets for
another system or component, and handler errors are counted, logged at
debug level and otherwise ignored: the vehicle keeps flying.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

logger = logging.getLogger(__name__)

Address = tuple[str, int]

Handler = Callable[[Message, Address], None]

COMP_ID_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
MAX_LEARNED_PEERS = 16


@dataclass
class LinkStats:
    """Packet counters of one endpoint."""

    accepted: int = 0
    """Valid packets addressed to us (or broadcast) and dispatched."""
    filtered: int = 0
    """Valid packets addressed to another system or component."""
    rejected: int = 0
    """Malformed datagrams or byte runs."""
    errors: int = 0
    """Handlers that raised."""
    sent: int = 0
    """Datagrams sent (one per message per peer)."""


class MavlinkEndpoint:
    """UDP MAVLink 2 endpoint of system `sysid`, component 1.

    Args:
        sysid: Our MAVLink system id.
        bind: Local (host, port) to receive on.
        outputs: Peers that always get our traffic.

    Raises:
        OSError: If the address cannot be bound (for example, in use).
    """

    def __init__(self, sysid: int, bind: Address, outputs: Sequence[Address]) -> None:
        self.sysid = sysid
        self.compid = COMP_ID_AUTOPILOT
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=self.compid)
        self.mav.robust_parsing = True
        self.handlers: dict[str, Handler] = {}
        self.stats = LinkStats()
        self.outputs: list[Address] = list(outputs)
        self.learned: list[Address] = []
        self.peers: list[Address] = list(self.outputs)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.address: Address = self.sock.getsockname()

    def fileno(self) -> int:
        """The socket's file descriptor (for selectors)."""
        return self.sock.fileno()

    def poll(self, max_datagrams: int = 256) -> int:
        """Read and dispatch every waiting datagram (bounded); never blocks."""
        count = 0
        while count < max_datagrams:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                logger.debug("sysid %d: receive error %s", self.sysid, exc)
                break
            count += 1
            self.handle_datagram(data, (addr[0], addr[1]))
        return count

    def handle_datagram(self, data: bytes, addr: Address) -> None:
        """Parse one datagram and dispatch the messages in it."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception as exc:  # a peer's bytes must never stop us
            logger.debug("sysid %d: unparsable datagram from %s: %s", self.sysid, addr, exc)
            msgs = []
            self.stats.rejected += 1
        self._reset_parser()
        for msg in msgs:
            self._dispatch(msg, addr)

    def _dispatch(self, msg: Message, addr: Address) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats.rejected += 1
            return
        if msg.get_srcSystem() == self.sysid:
            return
        self._learn(addr)
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if target_sys not in (0, self.sysid) or target_comp not in (0, self.compid):
            self.stats.filtered += 1
            return
        self.stats.accepted += 1
        handler = self.handlers.get(kind)
        if handler is None:
            return
        try:
            handler(msg, addr)
        except Exception:  # a bad request must never stop us
            self.stats.errors += 1
            logger.debug("sysid %d: handler for %s failed", self.sysid, kind, exc_info=True)

    def _learn(self, addr: Address) -> None:
        if addr in self.peers:
            return
        if len(self.learned) >= MAX_LEARNED_PEERS:
            self.learned.pop(0)
        self.learned.append(addr)
        self.peers = self.outputs + self.learned
        logger.info("sysid %d: new peer %s:%d", self.sysid, addr[0], addr[1])

    def _reset_parser(self) -> None:
        # A datagram holds whole packets; a truncated one must not eat the next datagram.
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def send(self, msg: Message) -> None:
        """Encode `msg` once and send it to every peer."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        for peer in self.peers:
            try:
                self.sock.sendto(buf, peer)
                self.stats.sent += 1
            except OSError as exc:
                logger.debug("sysid %d: send to %s failed: %s", self.sysid, peer, exc)

    def send_to(self, msg: Message, addr: Address) -> None:
        """Encode `msg` and send it to `addr` only (an answer to that peer)."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        try:
            self.sock.sendto(buf, addr)
            self.stats.sent += 1
        except OSError as exc:
            logger.debug("sysid %d: send to %s failed: %s", self.sysid, addr, exc)

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()
