"""STATUSTEXT encoding: a vehicle's text events as MAVLink, chunked as MAVLink 2 allows."""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

CHUNK = 50
"""Characters per STATUSTEXT (the message's text field)."""
MAX_CHUNKS = 4
"""Longer texts are cut after this many chunks."""


class StatusText:
    """Turns (severity, text) events into STATUSTEXT messages for one vehicle.

    Texts longer than one message are sent as chunks sharing a non-zero id, as
    MAVLink 2 defines; a one-message text has id 0.
    """

    def __init__(self, mav: mavlink2.MAVLink) -> None:
        self.mav = mav
        self._next_id = 1

    def encode(self, severity: int, text: str) -> list[Message]:
        """The STATUSTEXT message(s) carrying `text`."""
        raw = text.encode("ascii", errors="replace")[: CHUNK * MAX_CHUNKS]
        if len(raw) <= CHUNK:
            return [self.mav.statustext_encode(severity, raw)]
        text_id, self._next_id = self._next_id, self._next_id % 65535 + 1
        chunks = [raw[i : i + CHUNK] for i in range(0, len(raw), CHUNK)]
        if len(chunks[-1]) == CHUNK:
            chunks.append(b"")
        return [
            self.mav.statustext_encode(severity, chunk, text_id, seq)
            for seq, chunk in enumerate(chunks)
        ]
