"""pymavlink as a codec: datagrams in, decoded messages out; messages in, MAVLink 2 frames out.

The ``MAVLink`` object is built with ``file=None``: it never writes anywhere.
Each UDP datagram is parsed on its own (a frame never spans datagrams), so a
truncated or corrupt datagram costs exactly itself: its leftovers are dropped
and counted, and the next datagram starts clean. This module also converts
between pymavlink's mission messages and our ``MissionItem``.
"""

from __future__ import annotations

import math
from typing import Any, TypeAlias

from pymavlink.dialects.v20 import common as mavlink

from agentd.autopilot.command_client import SendCommand
from agentd.autopilot.items import MissionItem
from agentd.autopilot.mission_client import Action, SendAck, SendCount, SendItem, SendRequest, SendRequestList

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191

Message: TypeAlias = Any  # pymavlink.dialects.v20.common.MAVLink_message; pymavlink ships no type hints


def _nan(value: float | None) -> float:
    return math.nan if value is None else float(value)


def _none(value: float) -> float | None:
    return None if math.isnan(value) else float(value)


class Codec:
    """Encoder/decoder for one MAVLink endpoint (our system and component ids)."""

    def __init__(self, *, source_system: int, source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER) -> None:
        if not 1 <= source_system <= 255 or not 1 <= source_component <= 255:
            raise ValueError(f"MAVLink ids must be in 1..255, got system {source_system} component {source_component}")
        self.mav = mavlink.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True  # bad bytes come back as MAVLink_bad_data, not exceptions
        self.source_system = source_system
        self.source_component = source_component

    def decode(self, datagram: bytes) -> tuple[list[Message], int]:
        """The messages in one datagram, and how many malformed frames it held."""
        malformed = 0
        good: list[Message] = []
        try:
            parsed = self.mav.parse_buffer(datagram) or []
        except Exception:  # pymavlink raises bare MAVError/struct errors on odd input
            parsed, malformed = [], 1
        for msg in parsed:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                malformed += 1
            elif not isinstance(msg, mavlink.MAVLink_unknown):
                good.append(msg)
        if self.mav.buf_len() > 0:  # a frame cut short: it can never be completed
            malformed += 1
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        return good, malformed

    def encode(self, msg: Message) -> bytes:
        """``msg`` packed as a MAVLink 2 frame from our ids, with the next sequence number."""
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(frame)


def item_to_message(item: MissionItem, target_system: int, target_component: int) -> Message:
    """MISSION_ITEM_INT carrying ``item``."""
    return mavlink.MAVLink_mission_item_int_message(
        target_system, target_component, item.seq, item.frame, item.command, item.current, item.autocontinue,
        _nan(item.param1), _nan(item.param2), _nan(item.param3), _nan(item.param4),
        item.x, item.y, float(item.z), item.mission_type,
    )


def item_from_message(msg: Any) -> MissionItem:
    """A MissionItem from MISSION_ITEM_INT, or from MISSION_ITEM (float degrees, converted to ×1e7)."""
    if msg.get_type() == "MISSION_ITEM":
        # Only global frames carry degrees; 0, 3, 5, 6, 10, 11 are the global ones.
        scale = 1e7 if msg.frame in (0, 3, 5, 6, 10, 11) else 1e4
        x, y = round(msg.x * scale), round(msg.y * scale)
        frame = {0: 5, 3: 6, 10: 11}.get(msg.frame, msg.frame)  # the *_INT twin of a global frame
    else:
        x, y, frame = msg.x, msg.y, msg.frame
    return MissionItem(
        seq=msg.seq,
        frame=frame,
        command=msg.command,
        current=min(1, msg.current),
        autocontinue=min(1, msg.autocontinue),
        param1=_none(msg.param1),
        param2=_none(msg.param2),
        param3=_none(msg.param3),
        param4=_none(msg.param4),
        x=x,
        y=y,
        z=0.0 if math.isnan(msg.z) else float(msg.z),
        mission_type=msg.mission_type,
    )


def action_to_message(action: Action | SendCommand, target_system: int, target_component: int) -> Message:
    """The pymavlink message for one action of a mission or command machine."""
    ts, tc = target_system, target_component
    if isinstance(action, SendItem):
        return item_to_message(action.item, ts, tc)
    if isinstance(action, SendCount):
        return mavlink.MAVLink_mission_count_message(ts, tc, action.count, action.mission_type)
    if isinstance(action, SendRequest):
        return mavlink.MAVLink_mission_request_int_message(ts, tc, action.seq, action.mission_type)
    if isinstance(action, SendRequestList):
        return mavlink.MAVLink_mission_request_list_message(ts, tc, action.mission_type)
    if isinstance(action, SendAck):
        return mavlink.MAVLink_mission_ack_message(ts, tc, int(action.result), action.mission_type)
    if isinstance(action, SendCommand):
        return mavlink.MAVLink_command_long_message(ts, tc, action.command, action.confirmation,
                                                    *(_nan(p) for p in action.params))
    raise TypeError(f"not an action: {action!r}")
