"""MAVLink 2 message signing for a vehicle, when a key is configured.

With a key, every outgoing packet is signed and every incoming one must carry
a valid signature with a fresh timestamp (pymavlink's codec checks both);
unsigned or wrongly signed packets are rejected as malformed, except
RADIO_STATUS, which radios inject unsigned (as ArduPilot allows).
"""

from __future__ import annotations

import hashlib
import re
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

SIGNING_EPOCH = 1420070400
"""1 January 2015 UTC: MAVLink signing timestamps count 10 us from here."""
UNSIGNED_ALLOWED = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS})


def key_from_text(text: str) -> bytes:
    """A 32-byte key: 64 hex digits as given, anything else hashed as MAVProxy's passphrase.

    Raises:
        ValueError: If `text` is empty.
    """
    if not text:
        raise ValueError("signing key must not be empty")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode()).digest()


def enable(mav: mavlink2.MAVLink, key: bytes, link_id: int = 0) -> None:
    """Sign what `mav` sends and accept only signed packets (RADIO_STATUS excepted)."""
    if len(key) != 32:
        raise ValueError(f"signing key must be 32 bytes, got {len(key)}")
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.timestamp = int((time.time() - SIGNING_EPOCH) * 1e5)
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in UNSIGNED_ALLOWED
