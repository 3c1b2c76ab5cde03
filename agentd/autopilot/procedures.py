"""Multi-step flight procedures over an ``Autopilot``, the same for every autopilot.

Where an autopilot does a step its own way (which mode to arm in, what starts
the mission, the take-off altitude's datum, the item numbering, the streams to
ask for), the procedure asks the vehicle's ``Dialect`` (``dialects/``); no
autopilot is named here. A vehicle that answers the take-off with
MAV_RESULT_UNSUPPORTED is assumed to climb on its own when the mission starts.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from agentd.autopilot.command_client import Cmd, CommandResult
from agentd.autopilot.dialects import GENERIC, Dialect, Intent
from agentd.autopilot.errors import AutopilotError, CommandError
from agentd.autopilot.items import MAV_CMD_NAV_WAYPOINT, MissionItem
from agentd.autopilot.telemetry import Telemetry

if TYPE_CHECKING:
    from agentd.autopilot.autopilot import Autopilot

log = logging.getLogger("agentd.autopilot")

_UNSUPPORTED = CommandResult.MAV_RESULT_UNSUPPORTED


def dialect(ap: Autopilot) -> Dialect:
    """The vehicle's dialect (the generic one until its first HEARTBEAT)."""
    return ap.dialect or GENERIC


def to_vehicle_numbering(ap: Autopilot, items: Sequence[MissionItem]) -> list[MissionItem]:
    """Our items (seq 0..n-1) as the vehicle numbers them."""
    for i, item in enumerate(items):
        if item.seq != i:
            raise ValueError(f"items must be numbered 0..n-1: item {i} has seq {item.seq}")
    return dialect(ap).to_vehicle_numbering(items, ap.origin)


def from_vehicle_numbering(ap: Autopilot, items: Sequence[MissionItem]) -> list[MissionItem]:
    """The vehicle's items in our numbering (e.g. ArduPilot's home item dropped)."""
    return dialect(ap).from_vehicle_numbering(items)


def request_streams(ap: Autopilot) -> None:
    """Ask for the telemetry the dialect says the vehicle does not stream by itself.

    Fire and forget: a NACK only means it streams anyway or never will.
    """
    assert ap.target_system is not None
    for msg_id, hz in dialect(ap).streams:
        ap.send(mavlink.MAVLink_command_long_message(ap.target_system, ap.target_component,
                                                     Cmd.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                     msg_id, 1e6 / hz, 0, 0, 0, 0, 0))


async def set_mode(ap: Autopilot, intent: Intent) -> None:
    """MAV_CMD_DO_SET_MODE with the autopilot's own number for ``intent``."""
    d = dialect(ap)
    params = d.set_mode_params(ap.vehicle_type or 0, intent)
    if params is None:
        raise AutopilotError(f"a {d.name} autopilot has no custom mode for {intent.value}")
    await ap.command(Cmd.MAV_CMD_DO_SET_MODE, *params)


async def command_or_mode(ap: Autopilot, intent: Intent, command: int, *params: float | None) -> None:
    """Send ``command``; if the vehicle does not support it, switch to the mode for ``intent`` instead."""
    try:
        await ap.command(command, *params)
    except CommandError as exc:
        if exc.result != _UNSUPPORTED or dialect(ap).set_mode_params(ap.vehicle_type or 0, intent) is None:
            raise
        log.info("autopilot.command_unsupported command=%d fallback=mode:%s", command, intent.value)
        await set_mode(ap, intent)


def on_ground(t: Telemetry) -> bool:
    """Known to be on the ground: EXTENDED_SYS_STATE says so, or (if absent) it is below 1 m above home."""
    if t.landed is not None:
        return t.landed
    return t.alt is not None and t.alt < 1.0


def _airborne(t: Telemetry) -> bool:
    # Altitude streams faster than EXTENDED_SYS_STATE: a climb shows there first.
    return t.landed is False or (t.alt is not None and t.alt >= 1.0)


def takeoff_altitude(ap: Autopilot) -> float:
    """The first waypoint's altitude above home, or the configured default."""
    for item in ap.uploaded or ():
        if item.command == MAV_CMD_NAV_WAYPOINT:
            return item.z
    return ap.takeoff_altitude_m


async def takeoff(ap: Autopilot) -> None:
    """MAV_CMD_NAV_TAKEOFF to the mission altitude, then wait until the vehicle is off the ground."""
    alt = takeoff_altitude(ap)
    t = ap.telemetry
    home_amsl = t.alt_amsl - t.alt if t.alt_amsl is not None and t.alt is not None else ap.origin.alt
    param7 = dialect(ap).takeoff_param7(alt, home_amsl)
    try:
        await ap.command(Cmd.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, None, None, None, param7)
    except CommandError as exc:
        if exc.result != _UNSUPPORTED:
            raise
        log.info("autopilot.takeoff_unsupported: the mission is expected to climb by itself")
        return
    await ap.wait_for(_airborne, timeout=ap.takeoff_timeout)


async def start_mission(ap: Autopilot, first: int) -> None:
    """Arm, take off if needed and run the mission from our item ``first``, the dialect's way."""
    d = dialect(ap)
    if not ap.telemetry.armed:
        if d.arm_mode is not None:
            await set_mode(ap, d.arm_mode)
        await ap.command(Cmd.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    if on_ground(ap.telemetry):
        await takeoff(ap)
    if d.start_mode is not None:
        await set_mode(ap, d.start_mode)
    count = len(ap.uploaded) if ap.uploaded is not None else ap.telemetry.mission_count
    last = count - 1 + ap.seq_offset if count else 0
    try:
        await ap.command(Cmd.MAV_CMD_MISSION_START, first + ap.seq_offset, last)
    except CommandError as exc:
        if exc.result != _UNSUPPORTED:
            raise
        if d.start_fallback is not None:
            await set_mode(ap, d.start_fallback)
        elif d.start_mode is None:  # in its start mode it already flies the mission; otherwise no other way
            raise
    log.info("mission.started first=%d system=%s", first, ap.target_system)


async def hold(ap: Autopilot) -> None:
    """The dialect's hold mode, or MAV_CMD_DO_PAUSE_CONTINUE where it has none."""
    d = dialect(ap)
    if d.hold_mode is None:
        await ap.command(Cmd.MAV_CMD_DO_PAUSE_CONTINUE, 0)
    else:
        await set_mode(ap, d.hold_mode)


async def set_current(ap: Autopilot, seq: int) -> None:
    """MAV_CMD_DO_SET_MISSION_CURRENT; the MISSION_SET_CURRENT message for autopilots without the command."""
    if seq < 0 or (ap.uploaded is not None and seq >= len(ap.uploaded)):
        raise ValueError(f"item {seq} is not in the uploaded mission")
    raw = seq + ap.seq_offset
    try:
        await ap.command(Cmd.MAV_CMD_DO_SET_MISSION_CURRENT, raw)
        return
    except CommandError as exc:
        if exc.result != _UNSUPPORTED:
            raise
    assert ap.target_system is not None
    for _ in range(ap.command_retries + 1):
        ap.send(mavlink.MAVLink_mission_set_current_message(ap.target_system, ap.target_component, raw))
        try:
            await ap.wait_for(lambda t: t.mission_current == seq, timeout=ap.command_timeout)
            return
        except AutopilotError:
            continue
    raise AutopilotError(f"vehicle did not make item {seq} current after {ap.command_retries} retries")
