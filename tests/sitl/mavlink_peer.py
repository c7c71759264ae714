"""A loopback MAVLink 2 peer for tests, built on pymavlink's codec and a UDP socket."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message

Address = tuple[str, int]


class MavlinkPeer:
    """Plays the ground station: system 255, component 190, on a free local port."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port: int = self.sock.getsockname()[1]
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.latest: dict[tuple[int, str], MAVLink_message] = {}
        self.statustexts: list[tuple[int, str]] = []
        """Every STATUSTEXT received: (sysid, text)."""

    def send(self, msg: MAVLink_message, addr: Address) -> None:
        self.sock.sendto(msg.pack(self.mav), addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes, addr: Address) -> None:
        self.sock.sendto(data, addr)

    def recv_one(self) -> list[MAVLink_message]:
        try:
            data, _ = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        msgs = [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        for m in msgs:
            self.latest[(m.get_srcSystem(), m.get_type())] = m
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append((m.get_srcSystem(), m.text))
        return msgs

    def wait_for(
        self,
        kind: str,
        sysid: int | None = None,
        cond: Callable[[MAVLink_message], bool] = lambda _m: True,
        timeout_s: float = 5.0,
    ) -> MAVLink_message:
        """The first message of type `kind` (from `sysid`) satisfying `cond`; bounded wait."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.recv_one():
                if m.get_type() != kind or (sysid is not None and m.get_srcSystem() != sysid):
                    continue
                if cond(m):
                    return m
        raise TimeoutError(f"no {kind} from {sysid} matching in {timeout_s} s")

    def command(
        self, addr: Address, sysid: int, command: int, *params: float, timeout_s: float = 5.0,
        attempts: int = 1,
    ) -> int:  # fmt: skip
        """Send COMMAND_LONG and return the MAV_RESULT of its COMMAND_ACK.

        With ``attempts`` > 1 an unanswered command is sent again, its confirmation
        field counting the retransmissions, as ground stations do over a lossy link.
        """
        p = list(params) + [0.0] * (7 - len(params))
        for attempt in range(attempts):
            self.send(self.mav.command_long_encode(sysid, 1, command, attempt, *p), addr)
            try:
                ack = self.wait_for(
                    "COMMAND_ACK", sysid, lambda m: m.command == command, timeout_s=timeout_s
                )
                return int(ack.result)
            except TimeoutError:
                if attempt + 1 >= attempts:
                    raise
        raise ValueError(f"attempts must be at least 1, not {attempts}")

    def command_int(
        self, addr: Address, sysid: int, command: int, frame: int, params: tuple[float, ...],
        x: int = 0, y: int = 0, z: float = 0.0, timeout_s: float = 5.0,
    ) -> int:  # fmt: skip
        """Send COMMAND_INT and return the MAV_RESULT of its COMMAND_ACK."""
        p = list(params) + [0.0] * (4 - len(params))
        msg = self.mav.command_int_encode(sysid, 1, frame, command, 0, 0, *p, x, y, z)
        self.send(msg, addr)
        ack = self.wait_for(
            "COMMAND_ACK", sysid, lambda m: m.command == command, timeout_s=timeout_s
        )
        return int(ack.result)

    def drain(self) -> None:
        """Forget what is queued on the socket, so the next message is a fresh one."""
        self.sock.setblocking(False)
        try:
            while True:
                try:
                    data, _ = self.sock.recvfrom(65535)
                except (BlockingIOError, InterruptedError):
                    break
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_type() == "STATUSTEXT":
                        self.statustexts.append((m.get_srcSystem(), m.text))
        finally:
            self.sock.settimeout(0.05)

    def wait_text(self, sysid: int, part: str, timeout_s: float = 5.0) -> str:
        """A STATUSTEXT from `sysid` containing `part`, received before or within the wait."""
        deadline = time.monotonic() + timeout_s
        while True:
            for source, text in self.statustexts:
                if source == sysid and part in text:
                    return text
            if time.monotonic() > deadline:
                raise TimeoutError(f"no STATUSTEXT with {part!r} from {sysid} in {timeout_s} s")
            self.recv_one()

    def close(self) -> None:
        self.sock.close()
