"""A MAVLink peer that loses a share of its packets both ways, on purpose and seeded."""

from __future__ import annotations

import random

from pymavlink.dialects.v20.ardupilotmega import MAVLink_message

from tests.sitl.mavlink_peer import Address, MavlinkPeer


class LossyPeer(MavlinkPeer):
    """Drops `share` of what it sends and of what it receives (seeded, so reproducible)."""

    def __init__(self, share: float, seed: int = 1, **kwargs: int) -> None:
        super().__init__(**kwargs)
        self.share = share
        self.rng = random.Random(seed)
        self.dropped_out = 0
        self.dropped_in = 0

    def send(self, msg: MAVLink_message, addr: Address) -> None:
        if self.rng.random() < self.share:
            self.dropped_out += 1
            self.mav.seq = (self.mav.seq + 1) % 256
            return
        super().send(msg, addr)

    def recv_one(self) -> list[MAVLink_message]:
        msgs = super().recv_one()
        kept = [m for m in msgs if self.rng.random() >= self.share]
        self.dropped_in += len(msgs) - len(kept)
        return kept
