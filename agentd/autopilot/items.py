"""MAVLink mission items, and the conversion of an agreed itinerary into them.

A ``MissionItem`` mirrors MISSION_ITEM_INT field for field, so the mission
protocol machines and the codec move it without interpretation. Parameters the
protocol leaves "unset" travel as NaN on the wire; here they are ``None``, so two
items compare equal with ``==`` and nothing carries a NaN placeholder.

Sequence numbers start at 0 with the first real item (the PX4 convention: no
home position in item 0). The ArduPilot convention (item 0 is home) is handled
by the vehicle's dialect (``dialects/ardupilot.py``); callers never see it.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

from agentd.geo import enu_to_geo, to_e7
from agentd.model.mission import GeoOrigin

Point = tuple[float, float]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_MISSION_TYPE_MISSION = 0
SPEED_TYPE_GROUND = 1

_INT32 = (-(2**31), 2**31 - 1)


def _check_int(name: str, value: int, lo: int, hi: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")


def _check_float(name: str, value: float | None, *, optional: bool) -> None:
    if value is None and optional:
        return
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number{' or None' if optional else ''}, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class MissionItem:
    """One MISSION_ITEM_INT: ``x``/``y`` are degrees × 1e7 in global frames, ``None`` params mean "unset"."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float | None = 0.0
    param2: float | None = 0.0
    param3: float | None = 0.0
    param4: float | None = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MAV_MISSION_TYPE_MISSION

    def __post_init__(self) -> None:
        _check_int("seq", self.seq, 0, 65535)
        _check_int("frame", self.frame, 0, 255)
        _check_int("command", self.command, 0, 65535)
        _check_int("current", self.current, 0, 1)
        _check_int("autocontinue", self.autocontinue, 0, 1)
        _check_int("mission_type", self.mission_type, 0, 255)
        _check_int("x", self.x, *_INT32)
        _check_int("y", self.y, *_INT32)
        for name in ("param1", "param2", "param3", "param4"):
            _check_float(name, getattr(self, name), optional=True)
        _check_float("z", self.z, optional=False)

    def with_seq(self, seq: int) -> MissionItem:
        """The same item renumbered."""
        return replace(self, seq=seq)


def _f32(value: float | None) -> float | None:
    # The wire carries params and z as float32: compare what survives the trip.
    return None if value is None else struct.unpack("<f", struct.pack("<f", value))[0]


def mission_difference(expected: Sequence[MissionItem], actual: Sequence[MissionItem]) -> str | None:
    """Say how ``actual`` (downloaded) differs from ``expected`` (uploaded), or None if they match.

    The ``current`` flag is ignored (the vehicle sets it on its active item) and
    floats are compared at float32 precision, as the wire carries them.
    """
    if len(expected) != len(actual):
        return f"vehicle holds {len(actual)} items, expected {len(expected)}"
    for want, got in zip(expected, actual):
        for f in fields(MissionItem):
            if f.name == "current":
                continue
            a, b = getattr(want, f.name), getattr(got, f.name)
            if isinstance(a, float) or isinstance(b, float):
                a, b = _f32(a), _f32(b)
            if a != b:
                return f"item {want.seq}: {f.name} is {getattr(got, f.name)!r}, expected {getattr(want, f.name)!r}"
    return None


def itinerary_to_items(
    waypoints: Sequence[tuple[Point, float]],
    *,
    origin: GeoOrigin,
    altitude_m: float,
    speed_mps: float | None = None,
    acceptance_radius_m: float = 0.0,
) -> list[MissionItem]:
    """Mission items flying ``waypoints`` ((east, north) metres, hold seconds) in order.

    Each waypoint becomes a MAV_CMD_NAV_WAYPOINT in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    (param1 = hold seconds, param2 = acceptance radius, yaw left to the
    autopilot). With ``speed_mps`` a MAV_CMD_DO_CHANGE_SPEED (ground speed) comes
    first, so the vehicle flies the planner's cruise speed.
    """
    _check_float("altitude_m", altitude_m, optional=False)
    if speed_mps is not None:
        _check_float("speed_mps", speed_mps, optional=False)
        if speed_mps <= 0:
            raise ValueError(f"speed_mps must be > 0, got {speed_mps}")
    if acceptance_radius_m < 0:
        raise ValueError(f"acceptance_radius_m must be >= 0, got {acceptance_radius_m}")
    items: list[MissionItem] = []
    if speed_mps is not None:
        items.append(
            MissionItem(
                seq=0,
                frame=MAV_FRAME_MISSION,
                command=MAV_CMD_DO_CHANGE_SPEED,
                param1=float(SPEED_TYPE_GROUND),
                param2=float(speed_mps),
                param3=-1.0,  # throttle: no change
                param4=0.0,
            )
        )
    for i, ((east, north), hold_s) in enumerate(waypoints):
        _check_float(f"waypoints[{i}].hold_s", hold_s, optional=False)
        if hold_s < 0:
            raise ValueError(f"waypoints[{i}].hold_s must be >= 0, got {hold_s}")
        lat, lon = enu_to_geo(origin, east, north)
        items.append(
            MissionItem(
                seq=len(items),
                frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=MAV_CMD_NAV_WAYPOINT,
                param1=float(hold_s),
                param2=float(acceptance_radius_m),
                param3=0.0,
                param4=None,  # yaw: let the autopilot point along the track
                x=to_e7(lat),
                y=to_e7(lon),
                z=float(altitude_m),
            )
        )
    return items


def home_items(path: Sequence[Point], *, origin: GeoOrigin, altitude_m: float,
               speed_mps: float | None = None) -> list[MissionItem]:
    """A mission home along ``path`` (from the vehicle, around the zones, to its home), then RETURN_TO_LAUNCH.

    The waypoints keep the vehicle on its own altitude layer and off the
    no-fly zones; the closing MAV_CMD_NAV_RETURN_TO_LAUNCH, flown from above
    home, hands the descent and landing to the autopilot's own RTL (its RTL
    mode alone flies a straight line home, through whatever zone lies across).
    """
    if len(path) < 2:
        raise ValueError(f"a path home needs the start and home, got {len(path)} point(s)")
    items = itinerary_to_items([(p, 0.0) for p in path[1:]], origin=origin, altitude_m=altitude_m, speed_mps=speed_mps)
    items.append(MissionItem(seq=len(items), frame=MAV_FRAME_MISSION, command=MAV_CMD_NAV_RETURN_TO_LAUNCH,
                             param1=0.0, param2=0.0, param3=0.0, param4=0.0))
    return items


def waypoint_seqs(items: Sequence[MissionItem]) -> list[int]:
    """Sequence numbers of the NAV_WAYPOINT items, in itinerary order (index i = waypoint i)."""
    return [it.seq for it in items if it.command == MAV_CMD_NAV_WAYPOINT]
