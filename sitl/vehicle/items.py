"""Which mission items the vehicle flies, and how they map to the local frame.

Supported (anything else is MAV_MISSION_UNSUPPORTED):
- NAV_WAYPOINT (param1: hold seconds), NAV_LOITER_TIME (param1: seconds),
  NAV_TAKEOFF (param7 NaN: the configured altitude), NAV_LAND, in the frames
  GLOBAL, GLOBAL_RELATIVE_ALT and their _INT variants (others:
  MAV_MISSION_UNSUPPORTED_FRAME); TAKEOFF and LAND at latitude = longitude = 0
  act where the vehicle is;
- NAV_RETURN_TO_LAUNCH and DO_CHANGE_SPEED (param2: m/s; -1 no change, -2
  back to cruise speed), in any frame.
Following PX4, item 0 is the first real item: home is not stored in the
mission (it is reported in HOME_POSITION).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import Origin, geo_to_enu
from sitl.vehicle.flight import NavItem, NavKind
from sitl.vehicle.mission_item import GLOBAL_FRAMES, RELATIVE_FRAMES, MissionItem

_KIND = {
    mavlink.MAV_CMD_NAV_WAYPOINT: NavKind.GOTO,
    mavlink.MAV_CMD_NAV_LOITER_TIME: NavKind.GOTO,
    mavlink.MAV_CMD_NAV_TAKEOFF: NavKind.TAKEOFF,
    mavlink.MAV_CMD_NAV_LAND: NavKind.LAND,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: NavKind.RTL,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: NavKind.SPEED,
}
_POSITIONAL = frozenset({NavKind.GOTO, NavKind.TAKEOFF, NavKind.LAND})

SUPPORTED_COMMANDS = frozenset(_KIND)

# MAV_MISSION_RESULT codes, typed (pymavlink is untyped)
ACCEPTED: int = mavlink.MAV_MISSION_ACCEPTED
INVALID_PARAM1: int = mavlink.MAV_MISSION_INVALID_PARAM1
INVALID_PARAM2: int = mavlink.MAV_MISSION_INVALID_PARAM2
INVALID_PARAM5_X: int = mavlink.MAV_MISSION_INVALID_PARAM5_X
INVALID_PARAM6_Y: int = mavlink.MAV_MISSION_INVALID_PARAM6_Y
INVALID_PARAM7: int = mavlink.MAV_MISSION_INVALID_PARAM7
UNSUPPORTED: int = mavlink.MAV_MISSION_UNSUPPORTED
UNSUPPORTED_FRAME: int = mavlink.MAV_MISSION_UNSUPPORTED_FRAME


def _here(item: MissionItem, kind: NavKind) -> bool:
    return kind in (NavKind.TAKEOFF, NavKind.LAND) and item.x == 0 and item.y == 0


def check_item(item: MissionItem) -> int:
    """MAV_MISSION_ACCEPTED, or the MAV_MISSION_RESULT saying what is wrong with ``item``."""
    kind = _KIND.get(item.command)
    if kind is None:
        return UNSUPPORTED
    if kind is NavKind.SPEED:
        ok = math.isfinite(item.param2) and (item.param2 > 0 or item.param2 in (-1.0, -2.0))
        return ACCEPTED if ok else INVALID_PARAM2
    if kind not in _POSITIONAL:
        return ACCEPTED
    if item.frame not in GLOBAL_FRAMES:
        return UNSUPPORTED_FRAME
    if kind is NavKind.GOTO and (item.param1 < 0 or math.isinf(item.param1)):
        return INVALID_PARAM1
    if not _here(item, kind):
        if not -90.0 <= item.lat <= 90.0:
            return INVALID_PARAM5_X
        if not -180.0 <= item.lon <= 180.0:
            return INVALID_PARAM6_Y
    if kind is NavKind.GOTO and not math.isfinite(item.z):
        return INVALID_PARAM7
    if kind is NavKind.TAKEOFF and math.isinf(item.z):
        return INVALID_PARAM7
    return ACCEPTED


def to_nav(item: MissionItem, origin: Origin, *, home_amsl: float, default_alt: float) -> NavItem:
    """The local-frame form of an item that ``check_item`` accepted."""
    kind = _KIND[item.command]
    auto = bool(item.autocontinue)
    if kind is NavKind.SPEED:
        return NavItem(seq=item.seq, kind=kind, speed=item.param2, autocontinue=auto)
    if kind is NavKind.RTL:
        return NavItem(seq=item.seq, kind=kind, autocontinue=auto)
    here = _here(item, kind)
    east, north = (0.0, 0.0) if here else geo_to_enu(origin, item.lat, item.lon)
    if math.isnan(item.z):
        alt = default_alt
    else:
        alt = item.z if item.frame in RELATIVE_FRAMES else item.z - home_amsl
    hold = item.param1 if kind is NavKind.GOTO and math.isfinite(item.param1) else 0.0
    return NavItem(seq=item.seq, kind=kind, east=east, north=north, alt=alt, here=here, hold_s=hold,
                   autocontinue=auto)
