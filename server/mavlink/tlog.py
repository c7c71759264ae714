"""Telemetry logs in the ``.tlog`` format MAVProxy, pymavlink and QGroundControl replay.

Each record is an 8-byte big-endian timestamp (µs since the Unix epoch)
followed by one raw MAVLink packet, exactly as it came off the wire. A server
left running rotates to a new file past ``max_bytes`` and deletes logs older
than ``keep_s``, so the directory does not grow without bound.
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
    """Appends every accepted inbound message to a ``.tlog`` file, rotating by size and age."""

    def __init__(
        self, directory: Path, max_bytes: int = 100_000_000, keep_s: float = 14 * 86400.0
    ) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        self.directory = directory
        self.max_bytes = max_bytes
        self.keep_s = keep_s
        self._file: BinaryIO | None = None
        self._size = 0
        self.path = self._open()

    def __call__(self, msg: mavlink2.MAVLink_message, addr: Address) -> None:
        if self._file is None:
            return
        record = _STAMP.pack(int(time.time() * 1e6)) + bytes(msg.get_msgbuf())
        self._file.write(record)
        self._size += len(record)
        if self._size >= self.max_bytes:
            self._file.close()
            self.path = self._open()

    def _open(self) -> Path:
        self._prune()
        path = self.directory / time.strftime("%Y%m%d-%H%M%S.tlog")
        for n in range(1, 1000):
            if not path.exists():
                break
            path = path.with_name(f"{path.stem.split('_')[0]}_{n}.tlog")
        self._file, self._size = path.open("ab"), 0
        log.info("recording telemetry to %s", path)
        return path

    def _prune(self) -> None:
        cutoff = time.time() - self.keep_s
        for old in self.directory.glob("*.tlog"):
            try:
                if old.stat().st_mtime < cutoff:
                    old.unlink()
                    log.info("deleted telemetry log %s (older than %.0f days)", old,
                             self.keep_s / 86400)  # fmt: skip
            except OSError:
                continue

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def tlog_path(data_dir: Path) -> Path:
    """A new log file name under ``data_dir/tlogs`` for this server run."""
    return data_dir / "tlogs" / time.strftime("%Y%m%d-%H%M%S.tlog")
