"""MAVLink FTP refused at once: every request gets a NAK.

ArduCopter answers FTP, and ground stations try it first (MAVProxy fetches
parameters as ``@PARAM/param.pck``). This vehicle does not serve files, so a
quick NAK lets them fall back to the parameter protocol in one round trip
instead of waiting for their FTP timeout.
"""

from __future__ import annotations

import struct

HEADER = struct.Struct("<HBBBBBBI")
"""seq, session, opcode, size, req_opcode, burst_complete, padding, offset."""
OP_OPEN_FILE_RO = 4
OP_NAK = 129
ERR_FAIL = 1
ERR_FILE_NOT_FOUND = 10
PAYLOAD_LEN = 251
"""Bytes of FILE_TRANSFER_PROTOCOL.payload."""


def nak_payload(request: bytes | list[int]) -> list[int] | None:
    """The FILE_TRANSFER_PROTOCOL payload refusing `request`, None if it is too short.

    Opening a file answers "file not found" (what a client checks for);
    everything else answers "fail".
    """
    raw = bytes(request)
    if len(raw) < HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, offset = HEADER.unpack_from(raw)
    if opcode in (OP_NAK, OP_NAK - 1):
        return None
    error = ERR_FILE_NOT_FOUND if opcode == OP_OPEN_FILE_RO else ERR_FAIL
    reply = HEADER.pack((seq + 1) % 65536, session, OP_NAK, 1, opcode, 0, 0, offset) + bytes(
        [error]
    )
    return list(reply.ljust(PAYLOAD_LEN, b"\0"))
