"""Telemetry logs in the ``.tlog`` format MAVProxy, pymavlink and QGroundControl replay.

Each record is an 8-byte big-endian timestamp (µs since the Unix epoch)
followed by one raw MAVLink packet, exactly as it came off the wire.
"""

from __future__ import annotations

import logging
import struct
import time
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from server.mavlink.link import Address

log = logging.getLogger(__name__)
_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends every accepted inbound message to a ``.tlog`` file."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file: BinaryIO | None = path.open("ab")
        log.info("recording telemetry to %s", path)

    def __call__(self, msg: mavlink2.MAVLink_message, addr: Address) -> None:
        if self._file is None:
            return
        self._file.write(_STAMP.pack(int(time.time() * 1e6)) + bytes(msg.get_msgbuf()))

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def tlog_path(data_dir: Path) -> Path:
    """A new log file name under ``data_dir/tlogs`` for this server run."""
    return data_dir / "tlogs" / time.strftime("%Y%m%d-%H%M%S.tlog")
