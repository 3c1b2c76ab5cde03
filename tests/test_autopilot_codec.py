"""Pure pieces of the autopilot adapter: command machine, items, codec, modes, telemetry, URLs."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from agentd.autopilot.codec import Codec, action_to_message, item_from_message, item_to_message
from agentd.autopilot.command_client import Cmd, CommandResult, CommandState, CommandTransaction, SendCommand
from agentd.autopilot.errors import LinkError, TransitionError
from agentd.autopilot.items import MissionItem, itinerary_to_items, mission_difference, waypoint_seqs
from agentd.autopilot.link import Endpoint, default_url, parse_url
from agentd.autopilot.mission_client import MissionResult, SendAck, SendCount, SendRequest, SendRequestList
from agentd.autopilot.modes import Flavour, Intent, flavour_of, intent_mode_names, mode_name, px4_custom_mode, set_mode_params
from agentd.autopilot.telemetry import Telemetry, update
from agentd.geo import geo_to_enu
from agentd.model.mission import GeoOrigin

ORIGIN = GeoOrigin(lat=47.397742, lon=8.545594, alt=488.0)
VEHICLE = Codec(source_system=3, source_component=1)


def roundtrip(msg: mavlink.MAVLink_message) -> mavlink.MAVLink_message:
    """``msg`` as the companion decodes it after the vehicle encoded it."""
    (got,), bad = Codec(source_system=3, source_component=191).decode(VEHICLE.encode(msg))
    assert bad == 0
    return got


# -- command transaction ---------------------------------------------------------------------


def test_command_is_resent_with_increasing_confirmation_until_acknowledged() -> None:
    c = CommandTransaction(Cmd.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout=1.0, retries=2)
    (first,) = c.start(0.0)
    assert first == SendCommand(command=400, confirmation=0, params=(1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    (second,) = c.poll(1.0)
    assert second.confirmation == 1
    c.receive_ack(CommandResult.MAV_RESULT_ACCEPTED, 1.5)
    assert c.state is CommandState.DONE and c.resends == 1


def test_command_refusal_names_command_and_result() -> None:
    c = CommandTransaction(Cmd.MAV_CMD_NAV_TAKEOFF, (), timeout=1.0, retries=2)
    c.start(0.0)
    c.receive_ack(CommandResult.MAV_RESULT_TEMPORARILY_REJECTED, 0.1)
    assert c.state is CommandState.FAILED
    assert c.failure == "MAV_CMD_NAV_TAKEOFF refused: MAV_RESULT_TEMPORARILY_REJECTED"
    assert c.result == CommandResult.MAV_RESULT_TEMPORARILY_REJECTED


def test_command_gives_up_after_retries_and_in_progress_waits_longer() -> None:
    c = CommandTransaction(300, (), timeout=1.0, retries=1)
    c.start(0.0)
    assert c.poll(1.0) and c.poll(2.0) == []
    assert c.state is CommandState.FAILED and "no COMMAND_ACK for MAV_CMD_MISSION_START after 1 retries" in c.failure
    c = CommandTransaction(300, (), timeout=1.0, retries=1, progress_timeout=5.0)
    c.start(0.0)
    c.receive_ack(CommandResult.MAV_RESULT_IN_PROGRESS, 0.5)
    assert c.poll(2.0) == [] and c.state is CommandState.IN_PROGRESS  # no resend while in progress
    c.poll(5.5)
    assert c.state is CommandState.FAILED and "still in progress" in c.failure


def test_command_illegal_move_raises() -> None:
    c = CommandTransaction(300, (), timeout=1.0, retries=1)
    with pytest.raises(TransitionError, match="command MAV_CMD_MISSION_START: event ACCEPTED is not allowed in state IDLE"):
        c.receive_ack(0, 0.0)
    with pytest.raises(ValueError):
        CommandTransaction(300, (0,) * 8, timeout=1.0, retries=1)


# -- items -----------------------------------------------------------------------------------


def test_itinerary_becomes_speed_item_then_waypoints_at_the_right_place() -> None:
    got = itinerary_to_items([((100.0, 200.0), 5.0), ((-50.0, 0.0), 0.0)], origin=ORIGIN, altitude_m=30.0,
                             speed_mps=12.0)
    assert [it.seq for it in got] == [0, 1, 2]
    assert got[0].command == mavlink.MAV_CMD_DO_CHANGE_SPEED and got[0].param2 == 12.0
    wp = got[1]
    assert (wp.command, wp.frame, wp.param1, wp.param4, wp.z) == (16, 6, 5.0, None, 30.0)
    east, north = geo_to_enu(ORIGIN, wp.x / 1e7, wp.y / 1e7)
    assert east == pytest.approx(100.0, abs=0.02) and north == pytest.approx(200.0, abs=0.02)
    assert waypoint_seqs(got) == [1, 2]
    assert itinerary_to_items([((0.0, 0.0), 0.0)], origin=ORIGIN, altitude_m=30.0)[0].seq == 0


@pytest.mark.parametrize("kw, match", [
    ({"altitude_m": math.nan}, "altitude_m"),
    ({"speed_mps": 0.0}, "speed_mps"),
    ({"hold": -1.0}, "hold_s"),
])
def test_itinerary_rejects_bad_values(kw: dict, match: str) -> None:
    hold = kw.pop("hold", 0.0)
    args = {"origin": ORIGIN, "altitude_m": 30.0, **kw}
    with pytest.raises(ValueError, match=match):
        itinerary_to_items([((0.0, 0.0), hold)], **args)


def test_mission_item_validates_itself() -> None:
    with pytest.raises(ValueError, match="param1"):
        MissionItem(seq=0, frame=6, command=16, param1=math.nan)
    with pytest.raises(ValueError, match="x must be an integer"):
        MissionItem(seq=0, frame=6, command=16, x=2**31)


def test_mission_difference_ignores_current_and_float32_rounding() -> None:
    a = itinerary_to_items([((0.0, 0.0), 0.0)], origin=ORIGIN, altitude_m=30.0, speed_mps=12.3)
    b = [roundtrip_item(it) for it in a]
    assert b[0].param2 != 12.3  # float32 on the wire
    assert mission_difference(a, b) is None
    moved = [b[0], replace(b[1], x=b[1].x + 1, current=1)]
    assert mission_difference(a, moved) == f"item 1: x is {a[1].x + 1}, expected {a[1].x}"
    assert mission_difference(a, b[:1]) == "vehicle holds 1 items, expected 2"


def roundtrip_item(item: MissionItem) -> MissionItem:
    return item_from_message(roundtrip(item_to_message(item, 1, 1)))


def test_item_survives_the_wire_and_none_travels_as_nan() -> None:
    item = MissionItem(seq=4, frame=6, command=16, param1=2.5, param4=None, x=473977420, y=85455940, z=30.0)
    msg = roundtrip(item_to_message(item, 1, 1))
    assert math.isnan(msg.param4) and msg.get_type() == "MISSION_ITEM_INT"
    assert item_from_message(msg) == item


def test_legacy_mission_item_is_converted_to_int_form() -> None:
    msg = roundtrip(mavlink.MAVLink_mission_item_message(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 47.5, 8.5, 30, 0))
    item = item_from_message(msg)
    assert (item.frame, item.x, item.y) == (6, 475_000_000, 85_000_000)


# -- codec -----------------------------------------------------------------------------------


def test_codec_decodes_several_frames_and_counts_malformed_ones() -> None:
    hb = VEHICLE.encode(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
    ack = VEHICLE.encode(mavlink.MAVLink_mission_ack_message(3, 191, 0, 0))
    companion = Codec(source_system=3)
    msgs, bad = companion.decode(hb + ack)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "MISSION_ACK"] and bad == 0
    assert companion.decode(b"\x00garbage")[1] >= 1
    assert companion.decode(hb[:-3]) == ([], 1)  # truncated: dropped, not kept for the next datagram
    corrupt = bytearray(hb)
    corrupt[12] ^= 0xFF
    msgs, bad = companion.decode(bytes(corrupt) + ack)
    assert bad == 1 and [m.get_type() for m in msgs] == ["MISSION_ACK"]
    msgs, bad = companion.decode(hb)  # the parser starts clean after garbage
    assert (len(msgs), bad) == (1, 0)


def test_codec_encodes_mavlink2_with_our_ids_and_advancing_sequence() -> None:
    c = Codec(source_system=7, source_component=191)
    a = c.encode(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    b = c.encode(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))
    assert a[0] == 0xFD and (a[4], a[5], a[6]) == (0, 7, 191) and b[4] == 1
    with pytest.raises(ValueError):
        Codec(source_system=0)


def test_actions_become_the_standard_messages() -> None:
    assert action_to_message(SendCount(count=3, mission_type=0), 1, 1).get_type() == "MISSION_COUNT"
    assert action_to_message(SendRequest(seq=2, mission_type=0), 1, 1).get_type() == "MISSION_REQUEST_INT"
    assert action_to_message(SendRequestList(mission_type=0), 1, 1).get_type() == "MISSION_REQUEST_LIST"
    ack = action_to_message(SendAck(result=MissionResult.MAV_MISSION_ACCEPTED, mission_type=0), 1, 1)
    assert ack.get_type() == "MISSION_ACK"
    cmd = action_to_message(SendCommand(command=21, confirmation=2, params=(0, 0, 0, None, None, None, 0)), 5, 1)
    assert cmd.get_type() == "COMMAND_LONG" and cmd.confirmation == 2 and math.isnan(cmd.param5)
    assert cmd.target_system == 5


# -- modes -----------------------------------------------------------------------------------


def test_px4_modes_are_named_and_requested_as_main_and_sub_mode() -> None:
    assert mode_name(Flavour.PX4, 2, 1, px4_custom_mode(Intent.MISSION)) == "AUTO.MISSION"
    assert mode_name(Flavour.PX4, 2, 1, 3 << 16) == "POSCTL"
    assert set_mode_params(Flavour.PX4, 2, Intent.HOLD) == (1.0, 4.0, 3.0)
    assert intent_mode_names(Flavour.PX4, 2, Intent.RTL) == {"AUTO.RTL"}
    assert flavour_of(12) is Flavour.PX4 and flavour_of(3) is Flavour.ARDUPILOT and flavour_of(0) is Flavour.GENERIC


def test_ardupilot_modes_depend_on_the_vehicle_kind() -> None:
    assert set_mode_params(Flavour.ARDUPILOT, 2, Intent.MISSION) == (1.0, 3.0, 0.0)  # copter AUTO
    assert set_mode_params(Flavour.ARDUPILOT, 1, Intent.MISSION) == (1.0, 10.0, 0.0)  # plane AUTO
    assert set_mode_params(Flavour.ARDUPILOT, 10, Intent.HOLD) == (1.0, 4.0, 0.0)  # rover HOLD
    assert mode_name(Flavour.ARDUPILOT, 2, 1, 6) == "RTL"
    assert set_mode_params(Flavour.GENERIC, 2, Intent.HOLD) is None
    assert mode_name(Flavour.GENERIC, 2, 0, 0) == "BASE(0)"


# -- telemetry -------------------------------------------------------------------------------


def fold(*msgs: mavlink.MAVLink_message, seq_offset: int = 0) -> Telemetry:
    t = Telemetry()
    for i, m in enumerate(msgs):
        t = update(t, roundtrip(m), now=float(i), origin=ORIGIN, fuel_capacity=200.0, seq_offset=seq_offset)
    return t


def test_telemetry_snapshot_follows_the_standard_messages() -> None:
    lat, lon = 47.398642, 8.545594  # ~100 m north of the origin
    t = fold(
        mavlink.MAVLink_heartbeat_message(2, 12, 1 | 128, px4_custom_mode(Intent.MISSION), 4, 3),
        mavlink.MAVLink_global_position_int_message(0, round(lat * 1e7), round(lon * 1e7), 518000, 30000, 300, 400, 0, 9000),
        mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, 40, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10),
        mavlink.MAVLink_extended_sys_state_message(0, 2),
        mavlink.MAVLink_mission_current_message(2, 5, 3, 1),
        mavlink.MAVLink_mission_item_reached_message(1),
    )
    assert (t.mode, t.armed, t.last_heartbeat) == ("AUTO.MISSION", True, 0.0)
    assert t.north == pytest.approx(100.1, abs=0.1) and abs(t.east) < 0.01
    assert (t.alt, t.alt_amsl, t.groundspeed, t.heading) == (30.0, 518.0, 5.0, 90.0)
    assert (t.battery_pct, t.fuel, t.gps_ok, t.landed) == (40.0, 80.0, True, False)
    assert (t.mission_current, t.mission_count, t.last_reached) == (2, 5, 1)


def test_telemetry_unknown_values_stay_none_and_ardupilot_numbering_is_shifted() -> None:
    t = fold(mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0))
    assert t.battery_pct is None and t.fuel is None and not t.gps_ok
    t = fold(mavlink.MAVLink_mission_current_message(0, 4, 3, 1), mavlink.MAVLink_mission_item_reached_message(3),
             seq_offset=1)
    assert (t.mission_current, t.mission_count, t.last_reached) == (None, 3, 2)


# -- URLs ------------------------------------------------------------------------------------


def test_urls() -> None:
    assert default_url(3) == "udpin:127.0.0.1:14543"
    assert parse_url("udpin:127.0.0.1:14543") == Endpoint(mode="in", host="127.0.0.1", port=14543)
    assert parse_url("udp:0.0.0.0:14550").mode == "in"
    assert str(parse_url("udpout:127.0.0.1:14583")) == "udpout:127.0.0.1:14583"
    for bad in ("tcp:127.0.0.1:5760", "udpin:127.0.0.1", "udpout:127.0.0.1:0", "udpin:host:99999", "udpin::14540"):
        with pytest.raises(LinkError, match="MAVLink URL"):
            parse_url(bad)
