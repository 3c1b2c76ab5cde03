"""One stored mission item, exactly as MISSION_ITEM_INT carries it."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import from_e7

#: Frames whose x/y are latitude/longitude.
GLOBAL_FRAMES = frozenset({
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
})
#: Global frames whose altitude is relative to home (the others are AMSL).
RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})

_INT32 = 2**31


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    """A mission item in MISSION_ITEM_INT encoding (x, y in degE7 for global frames)."""

    seq: int
    frame: int
    command: int
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y"):
            value = getattr(self, name)
            if not isinstance(value, int) or not -_INT32 <= value < _INT32:
                raise ValueError(f"mission item {name} must be an int32, got {value!r}")

    @property
    def lat(self) -> float:
        return from_e7(self.x)

    @property
    def lon(self) -> float:
        return from_e7(self.y)

    def to_message(self, target_system: int, target_component: int, *, current: bool = False
                   ) -> mavlink.MAVLink_mission_item_int_message:
        """The MISSION_ITEM_INT that carries this item to ``target_system``/``target_component``."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, int(current),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, mavlink.MAV_MISSION_TYPE_MISSION)


def _encode_xy(frame: int, value: float, bad: int) -> tuple[int | None, int]:
    """A MISSION_ITEM float x/y as the int MISSION_ITEM_INT would carry, or the error code."""
    if not math.isfinite(value):
        return None, bad
    encoded = int(round(value * 1e7)) if frame in GLOBAL_FRAMES else int(round(value))
    if not -_INT32 <= encoded < _INT32:
        return None, bad
    return encoded, mavlink.MAV_MISSION_ACCEPTED


def item_from_message(msg: mavlink.MAVLink_message) -> tuple[MissionItem | None, int]:
    """Decode MISSION_ITEM_INT or (deprecated) MISSION_ITEM; the code says why not when None."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        x, code = _encode_xy(msg.frame, msg.x, mavlink.MAV_MISSION_INVALID_PARAM5_X)
        if x is None:
            return None, code
        y, code = _encode_xy(msg.frame, msg.y, mavlink.MAV_MISSION_INVALID_PARAM6_Y)
        if y is None:
            return None, code
    item = MissionItem(seq=int(msg.seq), frame=int(msg.frame), command=int(msg.command),
                       autocontinue=int(msg.autocontinue), param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, x=int(x), y=int(y), z=msg.z)
    return item, mavlink.MAV_MISSION_ACCEPTED
