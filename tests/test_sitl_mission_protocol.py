"""The vehicle-side mission protocol state machine, without sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.testing import wire
from sitl.vehicle.items import check_item
from sitl.vehicle.mission_protocol import _TRANSITIONS, Event, MissionProtocol, State, Timing

SYS = 7
GCS = ("127.0.0.1", 1111)
OTHER = ("127.0.0.1", 2222)
FENCE, RALLY = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
R = mavlink  # result codes: R.MAV_MISSION_*


def machine(capacity: int = 50) -> MissionProtocol:
    return MissionProtocol(system=SYS, component=1, validator=check_item, capacity=capacity, timing=Timing())


def item(seq: int, *, command: int = mavlink.MAV_CMD_NAV_WAYPOINT, frame: int = 6, lat: float = 40.85,
         lon: float = 14.27, alt: float = 30.0, hold: float = 0.0, mission_type: int = 0):
    return wire(mavlink.MAVLink_mission_item_int_message(
        SYS, 1, seq, frame, command, 0, 1, hold, 0, 0, 0, round(lat * 1e7), round(lon * 1e7 + seq), alt,
        mission_type))


def count(n: int, mission_type: int = 0, src: int = 255):
    return wire(mavlink.MAVLink_mission_count_message(SYS, 1, n, mission_type), system=src)


def request(seq: int, mission_type: int = 0, legacy: bool = False):
    if legacy:
        return wire(mavlink.MAVLink_mission_request_message(SYS, 1, seq, mission_type))
    return wire(mavlink.MAVLink_mission_request_int_message(SYS, 1, seq, mission_type))


def kinds(outcome) -> list[str]:
    return [m.get_type() for m, _ in outcome.out]


def ack_type(outcome) -> int:
    (msg, _), = outcome.out
    assert msg.get_type() == "MISSION_ACK", kinds(outcome)
    return msg.type


def upload(p: MissionProtocol, n: int, now: float = 0.0, peer=GCS) -> None:
    out = p.handle(count(n), peer, now)
    for seq in range(n):
        assert kinds(out) == ["MISSION_REQUEST_INT"] and out.out[0][0].seq == seq
        out = p.handle(item(seq), peer, now)
    assert ack_type(out) == R.MAV_MISSION_ACCEPTED and out.mission_changed


def test_every_state_event_pair_has_a_transition():
    assert set(_TRANSITIONS) == {(s, e) for s in State for e in Event}


def test_upload_requests_items_in_order_and_acks_addressed_to_the_requester():
    p = machine()
    out = p.handle(count(3), GCS, 0.0)
    msg, peer = out.out[0]
    assert (msg.get_type(), msg.seq, msg.target_system, msg.target_component, peer) == \
        ("MISSION_REQUEST_INT", 0, 255, 190, GCS)
    assert p.state is State.RECEIVING and p.mission == ()
    p.handle(item(0), GCS, 0.1)
    p.handle(item(1), GCS, 0.2)
    assert p.mission == ()  # replaced only when the upload completes
    out = p.handle(item(2), GCS, 0.3)
    assert ack_type(out) == R.MAV_MISSION_ACCEPTED
    assert out.out[0][0].mission_type == 0 and out.out[0][0].target_system == 255
    assert [i.seq for i in p.mission] == [0, 1, 2] and p.state is State.IDLE


def test_download_returns_the_items_exactly():
    p = machine()
    upload(p, 3)
    out = p.handle(wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, 0)), GCS, 1.0)
    assert kinds(out) == ["MISSION_COUNT"] and out.out[0][0].count == 3
    got = []
    for seq in (2, 0, 1, 1):  # any order, duplicates allowed (MAVProxy asks for several at once)
        (msg, peer), = p.handle(request(seq), GCS, 1.1).out
        assert msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq and peer == GCS
        got.append(msg)
    sent = item(2)
    assert (got[0].x, got[0].y, got[0].z, got[0].command, got[0].frame) == (sent.x, sent.y, sent.z, 16, 6)
    assert p.handle(wire(mavlink.MAVLink_mission_ack_message(SYS, 1, 0, 0)), GCS, 1.2).out == ()
    assert p.state is State.IDLE


def test_legacy_request_is_answered_with_mission_item_int():
    p = machine()
    upload(p, 1)
    (msg, _), = p.handle(request(0, legacy=True), GCS, 1.0).out
    assert msg.get_type() == "MISSION_ITEM_INT"


def test_legacy_float_mission_item_is_accepted_on_upload():
    p = machine()
    p.handle(count(1), GCS, 0.0)
    legacy = wire(mavlink.MAVLink_mission_item_message(SYS, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 40.851, 14.2712, 25.0, 0))
    assert ack_type(p.handle(legacy, GCS, 0.1)) == R.MAV_MISSION_ACCEPTED
    # MISSION_ITEM carries float32 degrees (why it is deprecated): equal to within one float32 step
    assert abs(p.mission[0].x - 408510000) <= 40 and abs(p.mission[0].y - 142712000) <= 40


def test_count_beyond_capacity_is_no_space():
    p = machine(capacity=5)
    assert ack_type(p.handle(count(6), GCS, 0.0)) == R.MAV_MISSION_NO_SPACE
    assert p.state is State.IDLE


@pytest.mark.parametrize("mission_type", [FENCE, RALLY])
def test_unsupported_mission_types_are_nacked_with_the_type_echoed(mission_type):
    p = machine()
    upload(p, 2)
    for msg in (count(3, mission_type), wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, mission_type)),
                request(0, mission_type), item(0, mission_type=mission_type),
                wire(mavlink.MAVLink_mission_clear_all_message(SYS, 1, mission_type))):
        (ack, _), = p.handle(msg, GCS, 1.0).out
        assert (ack.get_type(), ack.type, ack.mission_type) == ("MISSION_ACK", R.MAV_MISSION_UNSUPPORTED, mission_type)
    assert len(p.mission) == 2 and p.state is State.IDLE


def test_wrong_type_item_during_an_upload_does_not_disturb_it():
    p = machine()
    p.handle(count(2), GCS, 0.0)
    p.handle(item(0), GCS, 0.1)
    assert ack_type(p.handle(item(1, mission_type=FENCE), GCS, 0.2)) == R.MAV_MISSION_UNSUPPORTED
    assert ack_type(p.handle(item(1), GCS, 0.3)) == R.MAV_MISSION_ACCEPTED


def test_duplicate_items_are_dropped_and_items_from_ahead_re_request_the_expected_one():
    p = machine()
    p.handle(count(3), GCS, 0.0)
    p.handle(item(0), GCS, 0.1)
    assert p.handle(item(0), GCS, 0.11).out == ()  # duplicate: silently dropped
    (msg, _), = p.handle(item(2), GCS, 0.12).out  # skipped ahead: ask again for 1
    assert (msg.get_type(), msg.seq) == ("MISSION_REQUEST_INT", 1)
    p.handle(item(1), GCS, 0.13)
    assert ack_type(p.handle(item(2), GCS, 0.14)) == R.MAV_MISSION_ACCEPTED
    assert [i.seq for i in p.mission] == [0, 1, 2]


def test_item_beyond_the_announced_count_is_invalid_sequence_and_keeps_the_old_mission():
    p = machine()
    upload(p, 2)
    old = p.mission
    p.handle(count(2), GCS, 1.0)
    assert ack_type(p.handle(item(5), GCS, 1.1)) == R.MAV_MISSION_INVALID_SEQUENCE
    assert p.mission == old and p.state is State.IDLE


def test_items_without_an_upload_are_invalid_sequence():
    p = machine()
    assert ack_type(p.handle(item(0), GCS, 0.0)) == R.MAV_MISSION_INVALID_SEQUENCE


def test_a_late_duplicate_of_the_last_item_gets_the_ack_again():
    p = machine()
    upload(p, 2, now=0.0)
    assert ack_type(p.handle(item(1), GCS, 0.5)) == R.MAV_MISSION_ACCEPTED
    assert ack_type(p.handle(item(1), GCS, 10.0)) == R.MAV_MISSION_INVALID_SEQUENCE  # too late: stray


def test_request_beyond_the_mission_is_invalid_sequence():
    p = machine()
    upload(p, 2)
    p.handle(wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, 0)), GCS, 1.0)
    assert ack_type(p.handle(request(2), GCS, 1.1)) == R.MAV_MISSION_INVALID_SEQUENCE
    assert ack_type(p.handle(request(9), GCS, 1.2)) == R.MAV_MISSION_INVALID_SEQUENCE


@pytest.mark.parametrize(("kwargs", "code"), [
    ({"command": mavlink.MAV_CMD_NAV_LOITER_UNLIM}, R.MAV_MISSION_UNSUPPORTED),
    ({"frame": mavlink.MAV_FRAME_LOCAL_NED}, R.MAV_MISSION_UNSUPPORTED_FRAME),
    ({"lat": 95.0}, R.MAV_MISSION_INVALID_PARAM5_X),
    ({"lon": 190.0}, R.MAV_MISSION_INVALID_PARAM6_Y),
    ({"alt": math.nan}, R.MAV_MISSION_INVALID_PARAM7),
    ({"hold": -1.0}, R.MAV_MISSION_INVALID_PARAM1),
])
def test_bad_items_get_the_specific_nack_and_change_nothing(kwargs, code):
    p = machine()
    upload(p, 1)
    old = p.mission
    p.handle(count(2), GCS, 1.0)
    p.handle(item(0), GCS, 1.1)
    assert ack_type(p.handle(item(1, **kwargs), GCS, 1.2)) == code
    assert p.mission == old and p.state is State.IDLE


def test_busy_with_one_uploader_denies_another_and_carries_on():
    p = machine()
    p.handle(count(2), GCS, 0.0)
    for msg in (count(1, src=42), wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, 0), system=42),
                wire(mavlink.MAVLink_mission_clear_all_message(SYS, 1, 0), system=42)):
        out = p.handle(msg, OTHER, 0.1)
        assert ack_type(out) == R.MAV_MISSION_DENIED and out.out[0][1] == OTHER
        assert out.out[0][0].target_system == 42
    p.handle(item(0), GCS, 0.2)
    assert ack_type(p.handle(item(1), GCS, 0.3)) == R.MAV_MISSION_ACCEPTED


def test_same_address_other_component_is_another_counterpart():
    p = machine()
    p.handle(count(2), GCS, 0.0)
    other_component = wire(mavlink.MAVLink_mission_count_message(SYS, 1, 1, 0), system=255, component=191)
    assert ack_type(p.handle(other_component, GCS, 0.1)) == R.MAV_MISSION_DENIED


def test_a_download_blocks_nobody():
    p = machine()
    upload(p, 2)
    p.handle(wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, 0)), GCS, 1.0)
    assert p.state is State.SENDING
    (msg, peer), = p.handle(wire(request(1), system=42), OTHER, 1.1).out  # a stranger may read
    assert msg.get_type() == "MISSION_ITEM_INT" and peer == OTHER
    out = p.handle(count(1, src=42), OTHER, 1.2)  # and may upload: the download is over
    assert kinds(out) == ["MISSION_REQUEST_INT"] and p.state is State.RECEIVING


def test_missing_item_is_re_requested_then_the_upload_is_cancelled():
    t = Timing()
    p = machine()
    upload(p, 1)
    old = p.mission
    p.handle(count(3), GCS, 0.0)
    p.handle(item(0), GCS, 0.0)
    assert p.tick(t.item_timeout * 0.5).out == ()
    now = 0.0
    for _ in range(t.retries):
        now += t.item_timeout + 1e-6
        (msg, peer), = p.tick(now).out
        assert (msg.get_type(), msg.seq, peer) == ("MISSION_REQUEST_INT", 1, GCS)
    now += t.item_timeout + 1e-6
    assert ack_type(p.tick(now)) == R.MAV_MISSION_OPERATION_CANCELLED
    assert p.mission == old and p.state is State.IDLE
    assert p.tick(now + 100).out == ()


def test_a_silent_download_is_abandoned():
    p = machine()
    upload(p, 1)
    p.handle(wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, 0)), GCS, 0.0)
    assert p.tick(100.0).out == () and p.state is State.IDLE


def test_peer_ack_cancels_an_upload_and_keeps_the_old_mission():
    p = machine()
    upload(p, 1)
    old = p.mission
    p.handle(count(2), GCS, 1.0)
    p.handle(wire(mavlink.MAVLink_mission_ack_message(SYS, 1, R.MAV_MISSION_OPERATION_CANCELLED, 0)), GCS, 1.1)
    assert p.state is State.IDLE and p.mission == old


def test_zero_count_and_clear_all_empty_the_mission():
    p = machine()
    upload(p, 2)
    out = p.handle(count(0), GCS, 1.0)
    assert ack_type(out) == R.MAV_MISSION_ACCEPTED and out.mission_changed and p.mission == ()
    upload(p, 2)
    clear = wire(mavlink.MAVLink_mission_clear_all_message(SYS, 1, mavlink.MAV_MISSION_TYPE_ALL))
    out = p.handle(clear, GCS, 2.0)
    assert ack_type(out) == R.MAV_MISSION_ACCEPTED and out.out[0][0].mission_type == 0 and p.mission == ()


def test_empty_download_is_count_zero_and_stays_idle():
    p = machine()
    out = p.handle(wire(mavlink.MAVLink_mission_request_list_message(SYS, 1, 0)), GCS, 0.0)
    assert kinds(out) == ["MISSION_COUNT"] and out.out[0][0].count == 0 and p.state is State.IDLE


def test_the_uploader_may_start_over():
    p = machine()
    p.handle(count(3), GCS, 0.0)
    p.handle(item(0), GCS, 0.1)
    (msg, _), = p.handle(count(2), GCS, 0.2).out
    assert (msg.get_type(), msg.seq) == ("MISSION_REQUEST_INT", 0)
    p.handle(item(0), GCS, 0.3)
    assert ack_type(p.handle(item(1), GCS, 0.4)) == R.MAV_MISSION_ACCEPTED
    assert len(p.mission) == 2


def test_timing_scales_with_speedup_and_validates():
    assert Timing().scaled(10).item_timeout == pytest.approx(2.5)
    with pytest.raises(ValueError):
        Timing(item_timeout=0)
    with pytest.raises(ValueError):
        Timing(retries=-1)
