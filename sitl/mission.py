"""What a vehicle stores of the mission protocol: missions, fences and rally points.

Items are kept exactly as MISSION_ITEM_INT carries them, so a download gives
back what was uploaded. Mission item 0 is home, as in ArduPilot: whatever a
ground station uploads in slot 0 is kept as a placeholder, and a download
reports the vehicle's present home there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20.ardupilotmega import MAVLink_message as Message

M = mavlink2
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
MAX_ITEMS = {M.MAV_MISSION_TYPE_MISSION: 724, M.MAV_MISSION_TYPE_FENCE: 84,
             M.MAV_MISSION_TYPE_RALLY: 20}  # fmt: skip
"""Storage limits per list (ArduCopter SITL's, for 16 kB of storage)."""
_GLOBAL_FRAMES = frozenset({
    M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})  # fmt: skip


@dataclass(frozen=True)
class MissionItem:
    """One stored item, in MISSION_ITEM_INT's fields (x, y: 1e7 deg in global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = M.MAV_MISSION_TYPE_MISSION

    @classmethod
    def from_message(cls, msg: Message) -> MissionItem:
        """From a MISSION_ITEM_INT, or a float MISSION_ITEM (degrees scaled to 1e7)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            scale = 1e7 if msg.frame in _GLOBAL_FRAMES else 1e4
            x, y = round(x * scale), round(y * scale)
        return cls(
            msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
            msg.param2, msg.param3, msg.param4, int(x), int(y), float(msg.z),
            getattr(msg, "mission_type", M.MAV_MISSION_TYPE_MISSION),
        )  # fmt: skip

    def encode_int(self, mav: mavlink2.MAVLink, target: tuple[int, int]) -> Message:
        """This item as MISSION_ITEM_INT for `target` (system, component)."""
        return mav.mission_item_int_encode(
            target[0], target[1], self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x,
            self.y, self.z, self.mission_type,
        )  # fmt: skip

    def encode_float(self, mav: mavlink2.MAVLink, target: tuple[int, int]) -> Message:
        """This item as the older float MISSION_ITEM."""
        scale = 1e-7 if self.frame in _GLOBAL_FRAMES else 1e-4
        return mav.mission_item_encode(
            target[0], target[1], self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x * scale, self.y * scale, self.z, self.mission_type,
        )  # fmt: skip


class MissionStore:
    """The three lists of one vehicle; the mission list always starts with home."""

    def __init__(self) -> None:
        self.lists: dict[int, list[MissionItem]] = {t: [] for t in MISSION_TYPES}
        self.version = 0
        """Bumped on every change, so the AUTO runner can notice a new mission."""

    def items(self, mission_type: int) -> list[MissionItem]:
        """The stored items of `mission_type` (the mission without its home slot filled)."""
        return self.lists[mission_type]

    def count(self, mission_type: int) -> int:
        """Items of `mission_type` as a download reports them (home included)."""
        n = len(self.lists[mission_type])
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            return max(n, 1)
        return n

    def replace(self, mission_type: int, items: list[MissionItem]) -> None:
        """Store a whole uploaded list (seq numbers as uploaded, 0..n-1)."""
        cleaned = [replace(item, mission_type=mission_type) for item in items]
        self.lists[mission_type] = cleaned
        self.version += 1

    def clear(self, mission_type: int) -> None:
        """Remove every item of `mission_type` (MAV_MISSION_TYPE_ALL: every list)."""
        types = MISSION_TYPES if mission_type == M.MAV_MISSION_TYPE_ALL else (mission_type,)
        for t in types:
            self.lists[t] = []
        self.version += 1

    def item(self, mission_type: int, seq: int, home: MissionItem) -> MissionItem | None:
        """Item `seq` for a download (mission slot 0 is `home`); None if out of range."""
        if mission_type == M.MAV_MISSION_TYPE_MISSION and seq == 0:
            return home
        items = self.lists[mission_type]
        return items[seq] if 0 <= seq < len(items) else None
