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
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

logger = logging.getLogger(__name__)

Address = tuple[str, int]

Handler = Callable[[Message, Address], None]

COMP_ID_AUTOPILOT = mavlink2.MAV_COMP_ID_AUTOPILOT1
MAX_LEARNED_PEERS = 16
PEER_RATE_HZ = 1000.0
"""Datagrams per wall second one peer may have handled; beyond it they are dropped, counted."""
PEER_BURST = 200
"""Datagrams one peer may send at once (a parameter or mission burst) before the rate holds."""


class FleetRouter:
    """Lets every vehicle of a fleet be reached through any one vehicle's socket.

    A packet targeted at another system of the fleet is handed to that vehicle,
    with the sender's address, so it answers the sender directly; a
    ground-station HEARTBEAT is handed to every vehicle, so each learns the
    sender as a peer (and hears its ground station). This is what a shared
    port needs: a client that talks to one port can address any system id.
    Opt-in (`FleetConfig.relay`, ``--relay-fleet``): by default each port answers
    only for its own vehicle, as ArduPilot and PX4 SITL instances do, and packets
    for another system are filtered.
    """

    def __init__(self) -> None:
        self.endpoints: dict[int, MavlinkEndpoint] = {}

    def add(self, endpoint: MavlinkEndpoint) -> None:
        """Make `endpoint` reachable through its fleet."""
        self.endpoints[endpoint.sysid] = endpoint
        endpoint.router = self

    def forward(self, msg: Message, addr: Address, via: MavlinkEndpoint) -> bool:
        """Hand `msg` to the vehicle it targets; False if it is none of ours."""
        target = self.endpoints.get(getattr(msg, "target_system", 0))
        if target is None or target is via:
            return False
        target.deliver(msg, addr)
        return True

    def broadcast(self, msg: Message, addr: Address, via: MavlinkEndpoint) -> None:
        """Hand a broadcast `msg` to every other vehicle."""
        for endpoint in self.endpoints.values():
            if endpoint is not via and msg.get_srcSystem() != endpoint.sysid:
                endpoint.deliver(msg, addr)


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
    dropped: int = 0
    """Datagrams dropped unread because their peer was over its budget for the step."""
    routed: int = 0
    """Packets handed to another vehicle of the fleet (targeted at it, or heartbeats)."""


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
        self.router: FleetRouter | None = None
        self.peer_rate_hz = PEER_RATE_HZ
        self.peer_burst = PEER_BURST
        self._budget: dict[Address, float] = {}
        self._refilled_at = time.monotonic()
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

    def new_step(self) -> None:
        """A control step began: refill every peer's inbound budget for the wall time passed.

        Each peer has a bucket of `peer_burst` datagrams, refilled at `peer_rate_hz`;
        peers that are back to a full bucket are forgotten.
        """
        now = time.monotonic()
        refill = (now - self._refilled_at) * self.peer_rate_hz
        self._refilled_at = now
        if not self._budget or refill <= 0.0:
            return
        burst = float(self.peer_burst)
        for peer, left in list(self._budget.items()):
            left += refill
            if left >= burst:
                del self._budget[peer]
            else:
                self._budget[peer] = left

    def poll(self, max_datagrams: int = 64) -> int:
        """Read and dispatch waiting datagrams (bounded); never blocks.

        A peer whose budget is spent (see `new_step`) has the rest read and
        dropped unparsed (counted in `stats.dropped`), so one flooding peer
        costs a read per datagram and cannot starve the fleet's clock.
        """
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
            peer = (addr[0], addr[1])
            left = self._budget.get(peer, float(self.peer_burst))
            if left < 1.0:
                self.stats.dropped += 1
                continue
            self._budget[peer] = left - 1.0
            self.handle_datagram(data, peer)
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
        target_sys = getattr(msg, "target_system", 0)
        if target_sys not in (0, self.sysid):
            if self.router is not None and self.router.forward(msg, addr, self):
                self.stats.routed += 1
            else:
                self.stats.filtered += 1
            return
        if kind == "HEARTBEAT" and self.router is not None:
            self.router.broadcast(msg, addr, self)
        self.deliver(msg, addr)

    def deliver(self, msg: Message, addr: Address) -> None:
        """Handle a packet meant for this vehicle (or broadcast), received from `addr`."""
        self._learn(addr)
        if getattr(msg, "target_component", 0) not in (0, self.compid):
            self.stats.filtered += 1
            return
        kind = msg.get_type()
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
