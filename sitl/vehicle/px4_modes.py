"""Flight modes and their PX4 custom-mode encoding, so ground software can decode them.

The vehicle presents itself as ``MAV_AUTOPILOT_PX4``. PX4 packs its mode into
HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24`` (px4_custom_mode.h);
QGroundControl, MAVProxy and pymavlink (``mavutil.interpret_px4_mode``) decode
that. Our modes are all PX4 "AUTO" sub-modes:

| ours     | PX4 main/sub         | name shown by pymavlink/MAVProxy |
|----------|----------------------|----------------------------------|
| HOLD     | AUTO (4) / LOITER (3)  | LOITER                         |
| TAKEOFF  | AUTO (4) / TAKEOFF (2) | TAKEOFF                        |
| MISSION  | AUTO (4) / MISSION (4) | MISSION                        |
| RTL      | AUTO (4) / RTL (5)     | RTL                            |
| LAND     | AUTO (4) / LAND (6)    | LAND                           |
"""

from __future__ import annotations

import enum

from pymavlink.dialects.v20 import common as mavlink

PX4_MAIN_AUTO = 4


class FlightMode(enum.Enum):
    """What the vehicle is doing; the value is the PX4 AUTO sub-mode."""

    TAKEOFF = 2
    HOLD = 3
    MISSION = 4
    RTL = 5
    LAND = 6


#: base_mode bits common to every AUTO mode (as PX4 reports them).
AUTO_BASE_MODE = (
    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)


def encode(mode: FlightMode, armed: bool) -> tuple[int, int]:
    """HEARTBEAT ``(base_mode, custom_mode)`` for ``mode``."""
    base = AUTO_BASE_MODE | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return base, (PX4_MAIN_AUTO << 16) | (mode.value << 24)


def decode_custom(custom_mode: int) -> FlightMode | None:
    """The mode a HEARTBEAT-style ``custom_mode`` word names, or None if we do not fly it."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    return from_main_sub(main, sub)


def from_main_sub(main: int, sub: int) -> FlightMode | None:
    """The mode for MAV_CMD_DO_SET_MODE's ``param2`` (main) and ``param3`` (sub), or None."""
    if main != PX4_MAIN_AUTO:
        return None
    try:
        return FlightMode(sub)
    except ValueError:
        return None
