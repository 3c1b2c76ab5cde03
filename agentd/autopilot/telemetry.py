"""The vehicle as the companion last heard it: a frozen Telemetry snapshot and its pure update.

``update`` folds one decoded MAVLink message into a snapshot and returns the new
one (or the same object when the message says nothing new). It does no I/O and
reads no clock: the receive time comes in as ``now``. Unknown values are
``None``, never NaN or a sentinel.

Where the values come from (all standard common-dialect messages):
HEARTBEAT (mode, armed), GLOBAL_POSITION_INT (position, altitudes, velocity,
heading), VFR_HUD (ground speed, heading), SYS_STATUS and BATTERY_STATUS
(battery), GPS_RAW_INT (fix), EXTENDED_SYS_STATE (landed state),
MISSION_CURRENT and MISSION_ITEM_REACHED (mission progress).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from agentd.autopilot.dialects import dialect_for
from agentd.autopilot.dialects.base import MAV_MODE_FLAG_SAFETY_ARMED
from agentd.geo import geo_to_enu
from agentd.model.mission import GeoOrigin

GPS_FIX_3D = 3
_LANDED = {1: True, 2: False, 3: False, 4: False}  # MAV_LANDED_STATE: ON_GROUND, IN_AIR, TAKEOFF, LANDING


@dataclass(frozen=True, kw_only=True)
class Telemetry:
    """Latest known state of the vehicle; positions in the mission's local east/north frame."""

    east: float | None = None  # metres east of the mission origin
    north: float | None = None  # metres north of the mission origin
    lat: float | None = None  # degrees
    lon: float | None = None
    alt: float | None = None  # metres above home (GLOBAL_POSITION_INT.relative_alt)
    alt_amsl: float | None = None  # metres above mean sea level
    groundspeed: float | None = None  # m/s
    heading: float | None = None  # degrees, 0 = north, clockwise
    battery_pct: float | None = None  # 0..100
    fuel: float | None = None  # fuel units: battery_pct / 100 × the configured capacity
    mode: str = "UNKNOWN"
    armed: bool = False
    landed: bool | None = None  # from EXTENDED_SYS_STATE; None if the vehicle does not say
    mission_current: int | None = None  # our seq of the active item
    mission_count: int | None = None  # items the vehicle holds (MISSION_CURRENT.total), ours
    last_reached: int | None = None  # our seq of the last MISSION_ITEM_REACHED
    gps_fix: int | None = None  # GPS_RAW_INT.fix_type
    last_heartbeat: float | None = None  # receive time (the Autopilot's monotonic clock)

    def __post_init__(self) -> None:
        for name in ("east", "north", "lat", "lon", "alt", "alt_amsl", "groundspeed", "heading", "battery_pct", "fuel"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(v):
                raise ValueError(f"telemetry {name} must be finite or None, got {v!r}")

    @property
    def gps_ok(self) -> bool:
        """A 3D fix if the vehicle reports GPS_RAW_INT; otherwise, whether it reports a position at all."""
        if self.gps_fix is not None:
            return self.gps_fix >= GPS_FIX_3D
        return self.lat is not None


def _ours(raw_seq: int, seq_offset: int) -> int | None:
    seq = raw_seq - seq_offset
    return seq if seq >= 0 else None


def update(
    t: Telemetry, msg: Any, *, now: float, origin: GeoOrigin, fuel_capacity: float, seq_offset: int = 0
) -> Telemetry:
    """``t`` with what ``msg`` (a decoded pymavlink message from the autopilot) tells."""
    kind = msg.get_type()
    if kind == "HEARTBEAT":
        return replace(
            t,
            mode=dialect_for(msg.autopilot).mode_name(msg.type, msg.base_mode, msg.custom_mode),
            armed=bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED),
            last_heartbeat=now,
        )
    if kind == "GLOBAL_POSITION_INT":
        lat, lon = msg.lat / 1e7, msg.lon / 1e7
        east, north = geo_to_enu(origin, lat, lon)
        heading = t.heading if msg.hdg == 65535 else msg.hdg / 100.0
        return replace(
            t,
            lat=lat,
            lon=lon,
            east=east,
            north=north,
            alt=msg.relative_alt / 1000.0,
            alt_amsl=msg.alt / 1000.0,
            groundspeed=math.hypot(msg.vx, msg.vy) / 100.0,
            heading=heading,
        )
    if kind == "VFR_HUD":
        return replace(t, groundspeed=float(msg.groundspeed), heading=float(msg.heading % 360))
    if kind in ("SYS_STATUS", "BATTERY_STATUS"):
        if msg.battery_remaining < 0:  # -1: not reported
            return t
        pct = float(min(100, msg.battery_remaining))
        return replace(t, battery_pct=pct, fuel=fuel_capacity * pct / 100.0)
    if kind == "GPS_RAW_INT":
        return replace(t, gps_fix=int(msg.fix_type))
    if kind == "EXTENDED_SYS_STATE":
        return replace(t, landed=_LANDED.get(msg.landed_state))
    if kind == "MISSION_CURRENT":
        total = getattr(msg, "total", 65535)
        count = None if total == 65535 else max(0, total - seq_offset)
        return replace(t, mission_current=_ours(msg.seq, seq_offset), mission_count=count)
    if kind == "MISSION_ITEM_REACHED":
        return replace(t, last_reached=_ours(msg.seq, seq_offset))
    return t
