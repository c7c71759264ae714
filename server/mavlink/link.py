"""UDP MAVLink endpoints under asyncio, with pymavlink's generated codec.

Connection strings are the ones users know from MAVProxy and MAVSDK:

* ``udpin:HOST:PORT`` — bind and listen; peers are learned from traffic;
* ``udpout:HOST:PORT`` — send to a fixed peer from an ephemeral port.

System ids are learned from traffic (mavlink-router's model): a message for a
system goes only to the address that system was last heard from. Every inbound
datagram gets an explicit outcome (accepted / filtered / rejected) counted in
:attr:`MavlinkLink.stats`, and malformed bytes never raise out of the handler.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

log = logging.getLogger(__name__)

Address = tuple[str, int]
MAX_PEERS = 1024
"""Most peer addresses a link keeps a parser for (least recently heard forgotten first)."""
MessageHandler = Callable[[mavlink2.MAVLink_message, Address], None]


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


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink, endpoint: Endpoint) -> None:
        self.link = link
        self.endpoint = endpoint
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.link.receive(self, data, addr)

    def error_received(self, exc: Exception) -> None:
        log.debug("UDP error on %s: %s", self.endpoint, exc)


class MavlinkLink:
    """All the server's MAVLink endpoints, routing by learned system id."""

    def __init__(self, system_id: int, component_id: int) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.handlers: list[MessageHandler] = []
        self.stats: Counter[str] = Counter()
        self._protocols: list[_Protocol] = []
        self._routes: dict[int, tuple[_Protocol, Address]] = {}
        self._parsers: OrderedDict[Address, mavlink2.MAVLink] = OrderedDict()

    async def open(self, connection_strings: list[str]) -> None:
        """Bind or connect every endpoint."""
        loop = asyncio.get_running_loop()
        for text in connection_strings:
            ep = Endpoint.parse(text)
            local = (ep.host, ep.port) if ep.mode == "udpin" else None
            remote = (ep.host, ep.port) if ep.mode == "udpout" else None
            try:
                _, proto = await loop.create_datagram_endpoint(
                    lambda ep=ep: _Protocol(self, ep),  # type: ignore[misc]
                    local_addr=local,
                    remote_addr=remote,
                )
            except OSError as exc:
                raise OSError(f"cannot open MAVLink endpoint {text}: {exc.strerror}") from exc
            self._protocols.append(proto)
            log.info("MAVLink endpoint %s open", text)

    def close(self) -> None:
        """Close every endpoint."""
        for proto in self._protocols:
            if proto.transport is not None:
                proto.transport.close()
        self._protocols.clear()

    def receive(self, proto: _Protocol, data: bytes, addr: Address) -> None:
        """Decode one datagram; route and dispatch each message in it."""
        parser = self._parsers.get(addr)
        if parser is None:
            parser = self._parsers[addr] = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            if len(self._parsers) > MAX_PEERS:  # a scan or a spoofing peer: forget the oldest
                self._parsers.popitem(last=False)
                self.stats["peers_forgotten"] += 1
        else:
            self._parsers.move_to_end(addr)
        try:
            messages = parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises several types on garbage
            self.stats["rejected"] += 1
            log.debug("rejected datagram from %s: %s", addr, exc)
            return
        for msg in messages:
            self._dispatch(proto, msg, addr)

    def _dispatch(self, proto: _Protocol, msg: mavlink2.MAVLink_message, addr: Address) -> None:
        if msg.get_type() == "BAD_DATA":
            self.stats["rejected"] += 1
            return
        sysid = msg.get_srcSystem()
        if sysid == self.mav.srcSystem:
            self.stats["filtered"] += 1
            return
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
        if proto.transport is None:
            return False
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        remote = None if proto.endpoint.mode == "udpout" else addr
        proto.transport.sendto(buf, remote)
        return True

    def broadcast(self, msg: mavlink2.MAVLink_message) -> None:
        """Send ``msg`` to every udpout peer and every address a system was heard from."""
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        for proto in self._protocols:
            if proto.endpoint.mode == "udpout" and proto.transport is not None:
                proto.transport.sendto(buf, None)
        for proto, remote in {
            (p, a) for p, a in self._routes.values() if p.endpoint.mode == "udpin"
        }:
            if proto.transport is not None:
                proto.transport.sendto(buf, remote)

    def known_systems(self) -> list[int]:
        """System ids heard so far."""
        return sorted(self._routes)
