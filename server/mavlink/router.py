"""The ground-station router: one MAVLink port where a ground station sees the whole fleet.

It works as mavlink-router and MAVProxy's ``--out`` do. Each message from a
ground station goes to the vehicle it targets (``target_system``; 0 or no
target: every vehicle), and each vehicle message goes to the ground stations
it concerns (no target: all of them; a target: those heard with that system
id). The server itself shows as a component (its system and component id)
with its own HEARTBEAT.

Ground-station traffic never touches the server's own link: the router talks
to the vehicles from a socket of its own (the *uplink*), so a vehicle answers a
ground station's command or parameter request there, and the server's command
and parameter waits never see those answers. The fleet's streams reach the
ground stations by *forwarding what the server's link already receives* (a tap
on the link), not by a second telemetry stream from every vehicle: the vehicles
send nothing more than they send the server. A vehicle that a ground station has
talked to through the uplink learns the uplink as a peer and streams there too;
each vehicle packet is forwarded once, whichever socket brought it first
(MAVLink's per-sender sequence number tells a copy from a new packet).

A ``udpout`` endpoint streams the fleet from the start, without waiting for a
heartbeat, as MAVProxy ``--out`` and mavlink-router's UDP client endpoints do; a
ground station that connects to a ``udpin`` endpoint is served once it has been
heard, and until ``peer_timeout_s`` after it was last heard.

Endpoints use the link's connection strings: ``udpin:HOST:PORT`` listens for
ground stations that connect (MAVProxy ``--master udpout:...``),
``udpout:HOST:PORT`` sends to one that listens (QGroundControl on 14550).

Bounds: at most :data:`MAX_GCS_PEERS` ground stations (least recently heard
forgotten first, and any silent for ``peer_timeout_s``), a capped number of
system ids per peer and of parsers, no queue (a datagram is sent or dropped,
counted), and malformed or foreign packets are dropped and counted in
:attr:`GroundStationRouter.stats`.
"""

from __future__ import annotations

import logging
import time
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.mavlink import signing
from server.mavlink.link import Address, MavlinkLink, ParserPool, UdpProtocol, open_endpoint
from server.mavlink.vehicles import VehicleRegistry

log = logging.getLogger(__name__)

MAX_GCS_PEERS = 16
"""Ground stations the router serves at once."""
MAX_PEERS_TRACKED = 256
"""Vehicle components whose recent packets are remembered (beyond: forgotten at once)."""
MAX_SYSTEMS_PER_PEER = 8
"""System ids remembered per ground-station address (a GCS and a companion or two)."""
SEEN_PER_SENDER = 64
"""Recent packets remembered per vehicle component to forward a packet once (of 256 seqs)."""


@dataclass
class GcsPeer:
    """One ground station: where it is, which system ids it speaks as, when it was heard."""

    proto: UdpProtocol
    address: Address | None
    """None for a udpout endpoint's fixed peer."""
    systems: set[int] = field(default_factory=set)
    last_heard: float = field(default_factory=time.monotonic)
    """Wall clock (monotonic) of its latest message [s]."""
    fixed: bool = False
    """A udpout endpoint's peer: never forgotten, always live (streamed to from the start)."""


class GroundStationRouter:
    """Routes between ground stations and the fleet the server's link has heard."""

    def __init__(
        self,
        link: MavlinkLink,
        registry: VehicleRegistry,
        system_id: int,
        component_id: int,
        key: bytes | None = None,
        peer_timeout_s: float = 30.0,
    ) -> None:
        self.link = link
        self.registry = registry
        self.peer_timeout_s = peer_timeout_s
        self.stats: Counter[str] = Counter()
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        """The server's component as ground stations see it."""
        if key is not None:
            signing.enable(self.mav, key)
        self._gcs_parsers = ParserPool(self.stats, key, MAX_GCS_PEERS * 4)
        self._vehicle_parsers = ParserPool(self.stats, key)
        self._endpoints: list[UdpProtocol] = []
        self._uplink: UdpProtocol | None = None
        self.peers: OrderedDict[tuple[int, Address | None], GcsPeer] = OrderedDict()
        self._seen: dict[tuple[int, int], tuple[deque[tuple[int, int]], set[tuple[int, int]]]]
        self._seen = {}

    async def open(self, connection_strings: list[str]) -> None:
        """Open the ground-station endpoints and the uplink; tap the server's link."""
        self._uplink = await open_endpoint("udpin:0.0.0.0:0", self._from_vehicle)
        if self._from_link not in self.link.handlers:
            self.link.handlers.append(self._from_link)
        for text in connection_strings:
            proto = await open_endpoint(text, self._from_gcs)
            self._endpoints.append(proto)
            if proto.endpoint.mode == "udpout":
                self.peers[(id(proto), None)] = GcsPeer(
                    proto, None, last_heard=-float("inf"), fixed=True
                )

    def close(self) -> None:
        if self._from_link in self.link.handlers:
            self.link.handlers.remove(self._from_link)
        for proto in [*self._endpoints, *([self._uplink] if self._uplink else [])]:
            if proto.transport is not None:
                proto.transport.close()
        self._endpoints.clear()
        self._uplink = None
        self.peers.clear()

    # ground station -> vehicles

    def _from_gcs(self, proto: UdpProtocol, data: bytes, addr: Address) -> None:
        for msg in self._gcs_parsers.parse(data, addr):
            sysid = msg.get_srcSystem()
            if sysid == self.mav.srcSystem or sysid in self.registry.vehicles:
                self.stats["spoofed"] += 1  # a ground station speaking as the server or a vehicle
                continue
            self._learn(proto, addr, sysid)
            self.stats["from_gcs"] += 1
            target = getattr(msg, "target_system", 0)
            if target == self.mav.srcSystem:
                self._to_server(msg, proto, addr)
            elif target == 0:
                for vehicle in list(self.registry.vehicles):
                    self._to_vehicle(vehicle, msg.get_msgbuf())
            elif target in self.registry.vehicles:
                self._to_vehicle(target, msg.get_msgbuf())
            else:
                self.stats["unroutable"] += 1

    def _learn(self, proto: UdpProtocol, addr: Address, sysid: int) -> None:
        key = (id(proto), None if proto.endpoint.mode == "udpout" else addr)
        peer = self.peers.get(key)
        if peer is None:
            peer = self.peers[key] = GcsPeer(proto, key[1])
            log.info("ground station %s:%d (system %d) on the router", *addr, sysid)
            self._forget_beyond(MAX_GCS_PEERS)  # read at call time: tests lower it
        else:
            self.peers.move_to_end(key)
        peer.last_heard = time.monotonic()
        if sysid not in peer.systems and len(peer.systems) < MAX_SYSTEMS_PER_PEER:
            peer.systems.add(sysid)

    def _forget_beyond(self, most: int) -> None:
        learned = [k for k, p in self.peers.items() if not p.fixed]  # least recent first
        for key in learned[: max(0, len(self.peers) - most)]:
            del self.peers[key]
            self.stats["peers_forgotten"] += 1

    def _to_vehicle(self, sysid: int, buf: bytes) -> None:
        address = self.link.address(sysid)
        if self._uplink is None or address is None:
            self.stats["unroutable"] += 1
        elif self._uplink.sendto(buf, address, self.stats):
            self.stats["to_vehicles"] += 1

    def _to_server(self, msg: mavlink2.MAVLink_message, proto: UdpProtocol, addr: Address) -> None:
        """A message for the server's own component: a command is answered UNSUPPORTED."""
        self.stats["to_server"] += 1
        if msg.get_type() == "COMMAND_LONG":
            ack = self.mav.command_ack_encode(
                msg.command, mavlink2.MAV_RESULT_UNSUPPORTED, 0, 0,
                msg.get_srcSystem(), msg.get_srcComponent(),
            )  # fmt: skip
            self._send_gcs(proto, addr, self._pack(self.mav, ack))

    # vehicles -> ground stations

    def live_peers(self) -> list[GcsPeer]:
        """Ground stations to stream to: every udpout one, and those heard within
        ``peer_timeout_s``."""
        now = time.monotonic()
        return [p for p in self.peers.values()
                if p.fixed or now - p.last_heard <= self.peer_timeout_s]  # fmt: skip

    def _from_link(self, msg: mavlink2.MAVLink_message, _addr: Address) -> None:
        """A message the server's link received: forwarded if it is a vehicle's."""
        if msg.get_srcSystem() not in self.registry.vehicles:
            return
        peers = self.live_peers()
        if not peers:
            self.stats["no_gcs"] += 1
            return
        self._to_gcs(msg, peers, tapped=True)

    def _from_vehicle(self, proto: UdpProtocol, data: bytes, addr: Address) -> None:
        peers = self.live_peers()
        if not peers:
            self.stats["no_gcs"] += 1
            return
        for msg in self._vehicle_parsers.parse(data, addr):
            if msg.get_srcSystem() not in self.registry.vehicles:
                self.stats["foreign"] += 1  # only vehicles the server's link knows are routed
                continue
            self._to_gcs(msg, peers, tapped=False)

    def _to_gcs(self, msg: mavlink2.MAVLink_message, peers: list[GcsPeer], tapped: bool) -> None:
        """Send one vehicle packet to the ground stations it concerns, once."""
        if self._seen_before(msg):
            self.stats["duplicates"] += 1
            return
        target = getattr(msg, "target_system", 0)
        if tapped and target != 0 and not any(target in p.systems for p in peers):
            return  # an answer to the server (or to no ground station of ours)
        self.stats["from_vehicles"] += 1
        buf = msg.get_msgbuf()
        sent = False
        for peer in peers:
            if target == 0 or target in peer.systems:
                sent = self._send_gcs(peer.proto, peer.address, buf) or sent
        if not sent:
            self.stats["unroutable"] += 1

    def _seen_before(self, msg: mavlink2.MAVLink_message) -> bool:
        """True if this very packet (sender, sequence number, message id) was forwarded lately.

        A vehicle encodes a message once for all its peers, so the copy that reaches the
        uplink and the one the server's link received carry the same sequence number.
        """
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        key = (msg.get_seq(), msg.get_msgId())
        recent = self._seen.get(sender)
        if recent is None:
            if len(self._seen) >= 4 * MAX_PEERS_TRACKED:
                self._seen.clear()
            recent = self._seen[sender] = (deque(), set())
        order, keys = recent
        if key in keys:
            return True
        order.append(key)
        keys.add(key)
        if len(order) > SEEN_PER_SENDER:
            keys.discard(order.popleft())
        return False

    def _send_gcs(self, proto: UdpProtocol, addr: Address | None, buf: bytes) -> bool:
        if proto.sendto(buf, addr, self.stats):
            self.stats["to_gcs"] += 1
            return True
        return False

    # the server's own heartbeat, once a second

    def heartbeat(self) -> None:
        """The server's HEARTBEAT to every ground station.

        Ground stations silent for ``peer_timeout_s`` are forgotten first (a udpout
        one is kept). The vehicles are not heartbeated through the uplink: their
        streams come through the server's link, so none sends a second stream.
        """
        now = time.monotonic()
        for key, peer in list(self.peers.items()):
            if not peer.fixed and now - peer.last_heard > self.peer_timeout_s:
                del self.peers[key]
                self.stats["peers_timed_out"] += 1
        own = self._pack(self.mav, self._heartbeat_msg(self.mav))
        for peer in list(self.peers.values()):
            self._send_gcs(peer.proto, peer.address, own)

    @staticmethod
    def _heartbeat_msg(mav: mavlink2.MAVLink) -> mavlink2.MAVLink_message:
        return mav.heartbeat_encode(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE,
        )  # fmt: skip

    @staticmethod
    def _pack(mav: mavlink2.MAVLink, msg: mavlink2.MAVLink_message) -> bytes:
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        return bytes(buf)
