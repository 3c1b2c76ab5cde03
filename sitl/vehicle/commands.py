"""MAV_CMD handling (COMMAND_LONG / COMMAND_INT): one handler per command, in one table.

Each handler returns the MAV_RESULT for the COMMAND_ACK and any further
messages (addressed to the requester). Result codes follow common.xml:
UNSUPPORTED for a command we do not know, DENIED for bad parameters,
TEMPORARILY_REJECTED for a valid command the vehicle cannot carry out in its
present state (disarmed, on the ground, failed pre-arm check).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from sitl.vehicle.flight import Landed
from sitl.vehicle.px4_modes import FlightMode, from_main_sub
from sitl.vehicle.telemetry import BUILDERS

if TYPE_CHECKING:
    from sitl.vehicle.vehicle import Vehicle

Outgoing = tuple[mavlink.MAVLink_message, Hashable | None]

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force


@dataclass(frozen=True, kw_only=True)
class Command:
    """A decoded command: id, its seven params and who sent it."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    system: int
    component: int
    peer: Hashable
    confirmation: int = 0  # > 0: a retransmission (COMMAND_LONG only)

    def to(self, msg: mavlink.MAVLink_message) -> Outgoing:
        return (msg, self.peer)


Handler = Callable[["Vehicle", Command, float], tuple[int, list[Outgoing]]]


def _arm(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    arm, force = c.params[0] == 1.0, c.params[1] == FORCE_MAGIC
    if arm:
        reason = v.prearm_failure(now)
        if reason and not force:
            return REJECTED, [c.to(v.statustext(f"Arming denied: {reason}", mavlink.MAV_SEVERITY_CRITICAL))]
        v.flight.arm()
        return ACCEPTED, []
    if c.params[0] != 0.0:
        return DENIED, []
    if v.flight.landed is not Landed.ON_GROUND and not force:
        return REJECTED, [c.to(v.statustext("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL))]
    v.flight.disarm()
    return ACCEPTED, []


def _takeoff(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    amsl = c.params[6]
    alt = v.config.flight.altitude if math.isnan(amsl) else amsl - v.config.origin.alt  # PX4: param7 is AMSL
    if not (alt > 0 and math.isfinite(alt)):
        return DENIED, []
    if not v.flight.armed or v.flight.landed is not Landed.ON_GROUND:
        return REJECTED, []
    v.flight.set_mode(FlightMode.TAKEOFF, "takeoff command", takeoff_alt=alt)
    return ACCEPTED, []


def _mission_start(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    if not v.flight.items:
        return REJECTED, [c.to(v.statustext("Mission start denied: no mission", mavlink.MAV_SEVERITY_WARNING))]
    first = c.params[0]
    if not math.isnan(first) and first != 0:
        if first != int(first) or not v.flight.set_current(int(first)):
            return DENIED, []
    elif v.flight.complete:
        v.flight.set_current(0)
    v.flight.set_mode(FlightMode.MISSION, "mission start")
    return ACCEPTED, []


def _set_mode(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    base = int(c.params[0]) if math.isfinite(c.params[0]) else 0
    if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return DENIED, []
    if not (math.isfinite(c.params[1]) and math.isfinite(c.params[2])):
        return DENIED, []
    mode = from_main_sub(int(c.params[1]), int(c.params[2]))
    if mode is None:
        return DENIED, []
    return v.request_mode(mode, now), []


def _rtl(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    return v.request_mode(FlightMode.RTL, now), []


def _land(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    return v.request_mode(FlightMode.LAND, now), []


def _request_message(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    msg_id = int(c.params[0]) if math.isfinite(c.params[0]) else -1
    builder = BUILDERS.get(msg_id)
    if builder is None:
        return DENIED, []
    return ACCEPTED, [c.to(builder(v, now))]


def _send_one(msg_id: int) -> Handler:
    """Legacy request commands that mean 'send me this message once'."""

    def handler(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
        return ACCEPTED, [c.to(BUILDERS[msg_id](v, now))]

    return handler


def _set_message_interval(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    msg_id, interval_us = c.params[0], c.params[1]
    if not (math.isfinite(msg_id) and math.isfinite(interval_us)) or int(msg_id) not in BUILDERS:
        return DENIED, []
    if interval_us == -1:
        v.streams.set_interval(int(msg_id), None, now)
    elif interval_us == 0:
        v.streams.set_interval(int(msg_id), v.default_interval(int(msg_id)), now)
    elif interval_us > 0:
        v.streams.set_interval(int(msg_id), max(0.02, interval_us / 1e6), now)
    else:
        return DENIED, []
    return ACCEPTED, []


def _get_message_interval(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    msg_id = int(c.params[0]) if math.isfinite(c.params[0]) else -1
    if msg_id not in BUILDERS:
        return ACCEPTED, [c.to(mavlink.MAVLink_message_interval_message(max(0, msg_id) & 0xFFFF, 0))]
    wall = v.streams.intervals.get(msg_id)
    interval = -1 if wall is None else int(round(wall * 1e6))
    return ACCEPTED, [c.to(mavlink.MAVLink_message_interval_message(msg_id, interval))]


def _set_mission_current(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    seq = c.params[0]
    if not math.isfinite(seq) or seq != int(seq):
        return DENIED, []
    if seq == -1 and v.flight.items:  # "no change": keep the current item
        return ACCEPTED, []
    if not v.flight.set_current(int(seq)):
        return DENIED, [c.to(v.statustext(f"Mission item {int(seq)} does not exist", mavlink.MAV_SEVERITY_WARNING))]
    return ACCEPTED, []


def _change_speed(v: Vehicle, c: Command, now: float) -> tuple[int, list[Outgoing]]:
    speed = c.params[1]
    if speed == -2:
        v.flight.body.speed = v.config.flight.cruise_speed
    elif speed == -1:
        pass
    elif math.isfinite(speed) and speed > 0:
        v.flight.body.speed = speed
    else:
        return DENIED, []
    return ACCEPTED, []


HANDLERS: dict[int, Handler] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
    mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff,
    mavlink.MAV_CMD_MISSION_START: _mission_start,
    mavlink.MAV_CMD_DO_SET_MODE: _set_mode,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl,
    mavlink.MAV_CMD_NAV_LAND: _land,
    mavlink.MAV_CMD_REQUEST_MESSAGE: _request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _send_one(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
    mavlink.MAV_CMD_GET_HOME_POSITION: _send_one(mavlink.MAVLINK_MSG_ID_HOME_POSITION),
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
}


def from_message(msg: mavlink.MAVLink_message, peer: Hashable) -> Command:
    """A COMMAND_LONG or COMMAND_INT as a ``Command`` (COMMAND_INT x/y decoded from degE7)."""
    if msg.get_type() == "COMMAND_INT":
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
    else:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return Command(command=int(msg.command), params=params, system=msg.get_srcSystem(),
                   component=msg.get_srcComponent(), peer=peer, confirmation=int(getattr(msg, "confirmation", 0)))


def same_params(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Equal parameters, NaN (the spec's "use the default") equal to NaN."""
    return all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b))


def ack(c: Command, result: int) -> Outgoing:
    return c.to(mavlink.MAVLink_command_ack_message(c.command, result, 0, 0, c.system, c.component))


def execute(v: Vehicle, c: Command, now: float) -> list[Outgoing]:
    """Run ``c`` and answer with COMMAND_ACK (addressed to the sender) plus any replies."""
    handler = HANDLERS.get(c.command)
    result, extra = (UNSUPPORTED, []) if handler is None else handler(v, c, now)
    return [ack(c, result), *extra]
