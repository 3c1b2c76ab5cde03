"""Telemetry messages built from the vehicle's state, and the stream schedule.

Rates are wall-clock rates (a GCS judges link health and message rates by its
own clock); the vehicle converts them to mission time with its speedup.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import to_e7
from sitl.vehicle.flight import Landed
from sitl.vehicle.px4_modes import encode

if TYPE_CHECKING:
    from sitl.vehicle.vehicle import Vehicle

Builder = Callable[["Vehicle", float], mavlink.MAVLink_message]

VERSION = (0, 1, 0)
UINT16_MAX = 65535
INT16_MAX = 32767

SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY)

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

#: Default stream rates in messages per wall-clock second.
DEFAULT_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.2,
}


def _fuel_fraction(v: Vehicle) -> float:
    return max(0.0, min(1.0, v.flight.body.fuel / v.config.flight.fuel_capacity))


def _voltage_mv(v: Vehicle) -> int:
    """A 4S pack: 16.8 V full, 14.0 V empty."""
    return int(round((14.0 + 2.8 * _fuel_fraction(v)) * 1000))


def heartbeat(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    base, custom = encode(v.flight.mode, v.flight.armed)
    if not v.battery_ok(now) or v.flight.body.fuel <= 0:
        status = mavlink.MAV_STATE_CRITICAL
    else:
        status = mavlink.MAV_STATE_ACTIVE if v.flight.armed else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                                             base, custom, status, 3)


def sys_status(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    health = SENSORS
    if not v.gps_ok(now):
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_GPS
    if not v.battery_ok(now):
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    return mavlink.MAVLink_sys_status_message(SENSORS, SENSORS, health, 100, _voltage_mv(v), -1,
                                              int(round(100 * _fuel_fraction(v))), 0, 0, 0, 0, 0, 0, 0, 0, 0)


def extended_sys_state(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, v.flight.landed.value)


def global_position_int(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    lat, lon = v.position_geo()
    ve, vn, vu = v.flight.velocity
    f = v.flight
    return mavlink.MAVLink_global_position_int_message(
        v.boot_ms(now), to_e7(lat), to_e7(lon), int(round((v.config.origin.alt + f.alt) * 1000)),
        int(round(f.alt * 1000)), _cm(vn), _cm(ve), _cm(-vu), int(round(f.heading * 100)) % 36000)


def gps_raw_int(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    lat, lon = v.position_geo()
    ve, vn, _ = v.flight.velocity
    ok = v.gps_ok(now)
    fix = mavlink.GPS_FIX_TYPE_3D_FIX if ok else mavlink.GPS_FIX_TYPE_NO_FIX
    alt_mm = int(round((v.config.origin.alt + v.flight.alt) * 1000))
    return mavlink.MAVLink_gps_raw_int_message(
        int(now * 1e6) if now > 0 else 0, fix, to_e7(lat) if ok else 0, to_e7(lon) if ok else 0,
        alt_mm if ok else 0, 80 if ok else UINT16_MAX, 120 if ok else UINT16_MAX,
        min(UINT16_MAX - 1, abs(_cm(math.hypot(ve, vn)))), int(round(v.flight.heading * 100)) % 36000,
        12 if ok else 0, 0, 0, 0, 0, 0, 0)


def vfr_hud(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    ve, vn, vu = v.flight.velocity
    speed = math.hypot(ve, vn)
    throttle = 0 if v.flight.landed is Landed.ON_GROUND else 50
    return mavlink.MAVLink_vfr_hud_message(speed, speed, int(round(v.flight.heading)) % 360, throttle,
                                           v.config.origin.alt + v.flight.alt, vu)


def battery_status(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    frac = _fuel_fraction(v)
    failed = not v.battery_ok(now)
    if failed:
        state = mavlink.MAV_BATTERY_CHARGE_STATE_FAILED
    elif frac < 0.05:
        state = mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    elif frac < 0.15:
        state = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    elif frac < 0.30:
        state = mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    else:
        state = mavlink.MAV_BATTERY_CHARGE_STATE_OK
    voltages = [_voltage_mv(v)] + [UINT16_MAX] * 9
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, INT16_MAX, voltages, -1, -1, -1,
        int(round(100 * frac)), 0, state, [0, 0, 0, 0], 0,
        mavlink.MAV_BATTERY_FAULT_CELL_FAIL if failed else 0)


def mission_current(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    f = v.flight
    total = len(f.items) if f.items else UINT16_MAX
    in_mission = 1 if f.mode.name == "MISSION" else 2
    return mavlink.MAVLink_mission_current_message(f.current_seq, total, f.mission_state, in_mission)


def home_position(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    lat, lon = v.home_geo
    east, north = v.config.flight.home
    return mavlink.MAVLink_home_position_message(
        to_e7(lat), to_e7(lon), int(round(v.config.origin.alt * 1000)), north, east, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(max(0.0, now) * 1e6))


def autopilot_version(v: Vehicle, now: float) -> mavlink.MAVLink_message:
    major, minor, patch = VERSION
    sw = (major << 24) | (minor << 16) | (patch << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, v.config.system_id, [0] * 18)


def _cm(metres_per_s: float) -> int:
    return max(-32768, min(32767, int(round(metres_per_s * 100))))


BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}


class Streams:
    """When each telemetry message is next due; intervals are wall seconds."""

    def __init__(self, rates_hz: dict[int, float], *, speedup: float, now: float) -> None:
        self.speedup = speedup
        self.intervals: dict[int, float] = {}  # wall seconds; absent = not streamed
        self._due: dict[int, float] = {}
        for msg_id, hz in rates_hz.items():
            self.set_interval(msg_id, 1.0 / hz if hz > 0 else None, now)

    def set_interval(self, msg_id: int, wall_seconds: float | None, now: float) -> None:
        """Stream ``msg_id`` every ``wall_seconds`` (None stops it)."""
        if wall_seconds is None:
            self.intervals.pop(msg_id, None)
            self._due.pop(msg_id, None)
            return
        self.intervals[msg_id] = wall_seconds
        self._due[msg_id] = now

    def due(self, now: float) -> list[int]:
        """The messages due at ``now`` (each schedule moves on by one interval)."""
        out = []
        for msg_id, at in self._due.items():
            if now >= at:
                out.append(msg_id)
                step = self.intervals[msg_id] * self.speedup
                nxt = at + step
                self._due[msg_id] = nxt if nxt > now else now + step  # never burst to catch up
        return out
