"""MAVLink 2 signing on the server's side, when a key is configured.

The key is given as the SITL's ``--signing-key`` takes it (and MAVProxy's
``signing setup``): 64 hex digits are the 32-byte key itself, anything else is
a passphrase hashed with SHA-256. With a key, the server signs every packet it
sends and its parsers accept only packets with a valid signature and a fresh
timestamp (pymavlink's codec checks both), except RADIO_STATUS, which radios
inject unsigned.
"""

from __future__ import annotations

import hashlib
import re
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SIGNING_EPOCH = 1420070400
"""1 January 2015 UTC: MAVLink signing timestamps count 10 us from here."""
UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})


def key_from_text(text: str) -> bytes:
    """A 32-byte key: 64 hex digits as given, anything else hashed as MAVProxy's passphrase."""
    text = text.strip()
    if not text:
        raise ValueError("signing key must not be empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def key_from_settings(text: str | None, path: Path | None) -> bytes | None:
    """The key from ``signing_key`` or the file ``signing_key_file`` (either, not both)."""
    if text is not None and path is not None:
        raise ValueError("give signing_key or signing_key_file, not both")
    if path is not None:
        try:
            text = path.read_text()
        except OSError as exc:
            raise ValueError(f"cannot read signing key file {path}: {exc.strerror}") from None
    return None if text is None else key_from_text(text)


def _now() -> int:
    return int((time.time() - SIGNING_EPOCH) * 1e5)


def verify_only(mav: mavlink2.MAVLink, key: bytes) -> None:
    """Make the parser ``mav`` accept only packets signed with ``key`` (RADIO_STATUS excepted)."""
    if len(key) != 32:
        raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
    mav.signing.secret_key = key
    mav.signing.timestamp = _now()  # a new stream more than a minute older is a replay
    mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_ALLOWED


def enable(mav: mavlink2.MAVLink, key: bytes, link_id: int = 0) -> None:
    """Sign what ``mav`` sends with ``key`` (and check what it parses)."""
    verify_only(mav, key)
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
