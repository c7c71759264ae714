"""UDP MAVLink endpoints under asyncio, with pymavlink's generated codec.

Connection strings are the ones users know from MAVProxy and MAVSDK:

* ``udpin:HOST:PORT`` — bind and listen; peers are learned from traffic;
* ``udpout:HOST:PORT`` — send to a fixed peer from an ephemeral port.

System ids are learned from traffic (mavlink-router's model): a message for a
system goes only to the address that system was last heard from. Every inbound
datagram gets an explicit outcome (accepted / filtered / rejected) counted in
:attr:`MavlinkLink.stats`, and malformed bytes never raise out of the handler.

With a signing key (:mod:`server.mavlink.signing`) the link signs what it sends
and rejects unsigned or wrongly signed packets like malformed ones.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.mavlink import signing

log = logging.getLogger(__name__)

Address = tuple[str, int]
MAX_PEERS = 1024
"""Most peer addresses a link keeps a parser for (least recently heard forgotten first)."""
MessageHandler = Callable[[mavlink2.MAVLink_message, Address], None]
MAX_WRITE_BUFFER = 256 * 1024
"""Bytes a socket may have queued unsent (asyncio buffers when the kernel's is full); beyond
it a datagram is dropped and counted, so a stalled peer never grows the server's memory."""


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string."""

    mode: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> Endpoint:
        """Parse ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``."""
        try:
            mode, host, port = text.split(":")
            if mode not in ("udpin", "udpout"):
                raise ValueError
            return cls(mode, host, int(port))
        except ValueError:
            raise ValueError(
                f"bad MAVLink connection string {text!r}: "
                "expected udpin:HOST:PORT or udpout:HOST:PORT"
            ) from None

    def as_address(self) -> Address:
        return (self.host, self.port)


class UdpProtocol(asyncio.DatagramProtocol):
    """One UDP socket; every datagram goes to ``on_datagram(self, data, addr)``."""

    def __init__(
        self, on_datagram: Callable[[UdpProtocol, bytes, Address], None], endpoint: Endpoint
    ) -> None:
        self.on_datagram = on_datagram
        self.endpoint = endpoint
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.on_datagram(self, data, addr)

    def error_received(self, exc: Exception) -> None:
        log.debug("UDP error on %s: %s", self.endpoint, exc)

    def sendto(self, buf: bytes, addr: Address | None, stats: Counter[str]) -> bool:
        """Send one datagram (to the fixed peer of a udpout socket when ``addr`` is None).

        False, counted as ``dropped_busy``, when the socket is closed or its unsent
        bytes are past :data:`MAX_WRITE_BUFFER`.
        """
        transport = self.transport
        if transport is None or transport.is_closing():
            return False
        if transport.get_write_buffer_size() > MAX_WRITE_BUFFER:
            stats["dropped_busy"] += 1
            return False
        transport.sendto(buf, None if self.endpoint.mode == "udpout" else addr)
        return True


async def open_endpoint(
    text: str, on_datagram: Callable[[UdpProtocol, bytes, Address], None]
) -> UdpProtocol:
    """Bind (udpin) or connect (udpout) one endpoint; OSError names the connection string."""
    ep = Endpoint.parse(text)
    local = (ep.host, ep.port) if ep.mode == "udpin" else None
    remote = (ep.host, ep.port) if ep.mode == "udpout" else None
    try:
        _, proto = await asyncio.get_running_loop().create_datagram_endpoint(
            lambda: UdpProtocol(on_datagram, ep), local_addr=local, remote_addr=remote
        )
    except OSError as exc:
        raise OSError(f"cannot open MAVLink endpoint {text}: {exc.strerror}") from exc
    log.info("MAVLink endpoint %s open", text)
    return proto


class ParserPool:
    """One MAVLink parser per peer address, for at most ``capacity`` peers.

    The least recently heard peer is forgotten first (a scan or a spoofing peer
    cannot grow it); with a signing key every parser checks signatures.
    """

    def __init__(
        self, stats: Counter[str], key: bytes | None = None, capacity: int | None = None
    ) -> None:
        self.stats = stats
        self.key = key
        self.capacity = capacity
        self._parsers: OrderedDict[Address, mavlink2.MAVLink] = OrderedDict()

    def __len__(self) -> int:
        return len(self._parsers)

    def parse(self, data: bytes, addr: Address) -> list[mavlink2.MAVLink_message]:
        """The messages of one datagram from ``addr``; garbage counts as ``rejected``."""
        parser = self._parsers.get(addr)
        if parser is None:
            parser = self._parsers[addr] = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            if self.key is not None:
                signing.verify_only(parser, self.key)
            if len(self._parsers) > (self.capacity or MAX_PEERS):
                self._parsers.popitem(last=False)
                self.stats["peers_forgotten"] += 1
        else:
            self._parsers.move_to_end(addr)
        try:
            messages = parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises several types on garbage
            self.stats["rejected"] += 1
            log.debug("rejected datagram from %s: %s", addr, exc)
            return []
        finally:
            _forget_partial(parser, self.stats)
        good = [m for m in messages if m.get_type() != "BAD_DATA"]
        self.stats["rejected"] += len(messages) - len(good)
        return good


def _forget_partial(parser: mavlink2.MAVLink, stats: Counter[str]) -> None:
    """Drop a truncated packet left at the end of a datagram.

    A UDP datagram holds whole packets: bytes left over are garbage, and kept they
    would swallow the start of the peer's next datagram.
    """
    if parser.buf_len() > 0:
        stats["rejected"] += 1
    parser.buf = bytearray()
    parser.buf_index = 0
    parser.expected_length = mavlink2.HEADER_LEN_V1 + 2
    parser.have_prefix_error = False


class MavlinkLink:
    """All the server's MAVLink endpoints, routing by learned system id."""

    def __init__(self, system_id: int, component_id: int, key: bytes | None = None) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if key is not None:
            signing.enable(self.mav, key)
        self.key = key
        self.handlers: list[MessageHandler] = []
        self.stats: Counter[str] = Counter()
        self._protocols: list[UdpProtocol] = []
        self._routes: dict[int, tuple[UdpProtocol, Address]] = {}
        self._parsers = ParserPool(self.stats, key)

    async def open(self, connection_strings: list[str]) -> None:
        """Bind or connect every endpoint."""
        for text in connection_strings:
            self._protocols.append(await open_endpoint(text, self.receive))

    def close(self) -> None:
        """Close every endpoint."""
        for proto in self._protocols:
            if proto.transport is not None:
                proto.transport.close()
        self._protocols.clear()

    def receive(self, proto: UdpProtocol | None, data: bytes, addr: Address) -> None:
        """Decode one datagram; route and dispatch each message in it."""
        for msg in self._parsers.parse(data, addr):
            self._dispatch(proto, msg, addr)

    def _dispatch(
        self, proto: UdpProtocol | None, msg: mavlink2.MAVLink_message, addr: Address
    ) -> None:
        sysid = msg.get_srcSystem()
        if sysid == self.mav.srcSystem:
            self.stats["filtered"] += 1
            return
        if proto is not None:
            self._routes[sysid] = (proto, addr)
        self.stats["accepted"] += 1
        for handler in self.handlers:
            try:
                handler(msg, addr)
            except Exception:
                log.exception("handler failed on %s from system %d", msg.get_type(), sysid)

    def send(self, target_system: int, msg: mavlink2.MAVLink_message) -> bool:
        """Send ``msg`` to where ``target_system`` was last heard; False if unknown."""
        route = self._routes.get(target_system)
        if route is None:
            return False
        proto, addr = route
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return proto.sendto(buf, addr, self.stats)

    def broadcast(self, msg: mavlink2.MAVLink_message) -> None:
        """Send ``msg`` to every udpout peer and every address a system was heard from."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        for proto in self._protocols:
            if proto.endpoint.mode == "udpout":
                proto.sendto(buf, None, self.stats)
        for proto, remote in {
            (p, a) for p, a in self._routes.values() if p.endpoint.mode == "udpin"
        }:
            proto.sendto(buf, remote, self.stats)

    def address(self, system_id: int) -> Address | None:
        """Where ``system_id`` was last heard from (None: never, or through a fixed udpout peer)."""
        route = self._routes.get(system_id)
        if route is None:
            return None
        proto, addr = route
        return proto.endpoint.as_address() if proto.endpoint.mode == "udpout" else addr

    def known_systems(self) -> list[int]:
        """System ids heard so far."""
        return sorted(self._routes)
