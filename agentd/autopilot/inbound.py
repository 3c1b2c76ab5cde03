"""What the vehicle says: filter each message, feed the waiting machine, fold it into telemetry.

The inbound half of the ``Autopilot`` pump, kept apart so the class reads as its
API. ``receive`` is the UDP link's callback and runs on the loop. A message is
used only if it comes from the component we fly (system learned from the first
autopilot HEARTBEAT when not configured) and, if addressed, is addressed to us;
the rest is counted as ``foreign`` and dropped.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from agentd.autopilot.codec import item_from_message
from agentd.autopilot.dialects import dialect_for
from agentd.autopilot.link import Address
from agentd.autopilot.mission_client import MissionUpload
from agentd.autopilot.telemetry import update

if TYPE_CHECKING:
    from agentd.autopilot.autopilot import Autopilot

log = logging.getLogger("agentd.autopilot")

MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_INVALID = 8
_MISSION_IN = {"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM"}


def receive(ap: Autopilot, data: bytes, addr: Address) -> None:
    """Everything one datagram from the vehicle says, delivered where it belongs."""
    msgs, malformed = ap.codec.decode(data)
    ap._counters["malformed"] += malformed
    for msg in msgs:
        _handle(ap, msg, addr)


def is_vehicle_heartbeat(ap: Autopilot, msg: Any) -> bool:
    """A HEARTBEAT from an autopilot (not a GCS or companion) in the component we fly."""
    return (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == ap.target_component
            and msg.type not in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)
            and msg.autopilot != MAV_AUTOPILOT_INVALID)


def _handle(ap: Autopilot, msg: Any, addr: Address) -> None:
    src = msg.get_srcSystem()
    if ap.target_system is None and is_vehicle_heartbeat(ap, msg):
        ap.target_system = src
    if src != ap.target_system or msg.get_srcComponent() != ap.target_component:
        ap._counters["foreign"] += 1
        return
    to_sys, to_comp = getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)
    if to_sys not in (0, ap.codec.source_system) or to_comp not in (0, ap.codec.source_component):
        return  # addressed to someone else on the same vehicle link
    kind = msg.get_type()
    if is_vehicle_heartbeat(ap, msg):
        ap.dialect, ap.vehicle_type = dialect_for(msg.autopilot), msg.type  # followed if the vehicle reflashes
        if ap._link is not None:
            ap._link.set_peer(addr)
        ap._connected.set()
    if kind == "STATUSTEXT":
        text = msg.text.decode(errors="replace") if isinstance(msg.text, bytes) else str(msg.text)
        ap.last_statustext = (ap._now(), text)
        log.info("vehicle.statustext system=%s severity=%d text=%s", ap.target_system, msg.severity, text)
    if kind in _MISSION_IN:
        _route_mission(ap, msg, kind)
    elif kind == "COMMAND_ACK" and msg.command in ap._commands:
        machine, wake = ap._commands[msg.command]
        if not machine.finished:
            ap.emit(machine.receive_ack(msg.result, ap._now()))
            wake.set()
    before = ap.telemetry
    ap.telemetry = update(before, msg, now=ap._now(), origin=ap.origin,
                          fuel_capacity=ap.fuel_capacity, seq_offset=ap.seq_offset)
    reached = ap.telemetry.last_reached
    if kind == "MISSION_ITEM_REACHED" and reached is not None and reached != before.last_reached:
        _callback(ap, ap._reached_cbs, reached)  # once per item: some autopilots repeat the message
    if ap.telemetry is not before:
        _callback(ap, ap._telemetry_cbs, ap.telemetry)
        for pred, fut in ap._waiters:
            if not fut.done() and pred(ap.telemetry):
                fut.set_result(None)


def _route_mission(ap: Autopilot, msg: Any, kind: str) -> None:
    machine = ap._transfer
    if machine is None or machine.finished or getattr(msg, "mission_type", 0) != machine.mission_type:
        return
    now = ap._now()
    if isinstance(machine, MissionUpload):
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if kind == "MISSION_REQUEST":
                ap._counters["legacy_requests"] += 1
            ap.emit(machine.receive_request(msg.seq, now))
        elif kind == "MISSION_ACK":
            ap.emit(machine.receive_ack(msg.type, now))
    else:
        if kind == "MISSION_COUNT":
            ap.emit(machine.receive_count(msg.count, now))
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            try:
                item = item_from_message(msg)
            except ValueError:
                ap._counters["malformed"] += 1
                return
            ap.emit(machine.receive_item(item, now))
        elif kind == "MISSION_ACK":
            ap.emit(machine.receive_ack(msg.type, now))
    ap._transfer_wake.set()


def _callback(ap: Autopilot, cbs: Sequence[Callable[[Any], None]], arg: Any) -> None:
    for cb in cbs:
        try:
            cb(arg)
        except Exception:  # a listener's bug must not stop the pump
            ap._counters["callback_errors"] += 1
            log.exception("autopilot.callback_failed")
