"""The wire codec: round trips, strict rejection with reasons, and fuzzing that only ever yields PeerProtocolError."""

from __future__ import annotations

import math
import random
import time

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agentd.errors import PeerProtocolError
from agentd import wire
from agentd.wire import (MAX_CONSTRAINTS, MAX_PAYLOAD, Command, ConstraintSet, MessageRejected, MissionOffer,
                         Observation, Proposal, StatusQuery, StatusReply, VehicleState, Visit, canonical, decode,
                         decode_envelope, encode, tag_bytes, to_body)


def proposal(**kw):
    base = dict(vehicle=2, epoch=7, round=1, revision=3, committed="t4",
                itinerary=(Visit(target="t4", eta=12.5), Visit(target="t9", eta=40.0)), utility=0.125, sent_at=101.5)
    base.update(kw)
    return Proposal(**base)


def state(**kw):
    base = dict(vehicle=1, t=5.0, position=(10.0, -3.5), alt=30.0, fuel=88.0, mode="AUTO", intention="planning",
                committed=None, epoch=2, revision=4, constraints="0123456789abcdef")
    base.update(kw)
    return VehicleState(**base)


UNSIGNED = [
    proposal(),
    proposal(committed=None, itinerary=()),
    Observation(vehicle=3, target="t1", t=99.0, seq=17),
    state(),
    state(revision=None, constraints=""),
    ConstraintSet(vehicle=2, revision=4, commands=(b"\x81\xa1v\x01", b"")),
    ConstraintSet(vehicle=2, revision=0, commands=()),
    StatusQuery(),
    StatusReply(vehicle=4, t=1.0, status={"fuel": 50.0, "counters": {"deadline_misses": 0}, "itinerary": [["t1", 3.0]]}),
]


def raw(type_, body, *, sender=1, v=1, **extra):
    return msgpack.packb({"v": v, "type": type_, "from": sender, "body": body, **extra}, use_bin_type=True)


def reason_of(payload):
    with pytest.raises(MessageRejected) as e:
        decode(payload)
    return e.value.reason


@pytest.mark.parametrize("msg", UNSIGNED, ids=lambda m: m.TYPE)
def test_round_trip(msg):
    assert decode(encode(msg)) == msg


def test_envelope_shape_and_sender():
    env = msgpack.unpackb(encode(proposal()))
    assert env["v"] == 1 and env["type"] == "proposal" and env["from"] == 2
    assert env["body"]["itinerary"] == [["t4", 12.5], ["t9", 40.0]]
    assert decode_envelope(encode(StatusQuery(), sender="gcs")).sender == "gcs"


def test_ints_coerce_to_floats_and_lists_to_tuples():
    p = Proposal(vehicle=1, epoch=0, round=0, revision=0, committed=None, itinerary=[Visit(target="a", eta=3)],
                 utility=1, sent_at=0)
    assert isinstance(p.itinerary, tuple) and p.itinerary[0].eta == 3.0 and type(p.utility) is float
    assert decode(encode(p)) == p


@pytest.mark.parametrize("kw, fragment", [
    (dict(vehicle=-1), "vehicle must be >= 0"),
    (dict(vehicle=True), "vehicle must be an integer"),
    (dict(epoch=1.5), "epoch must be an integer"),
    (dict(utility=math.nan), "utility must be finite"),
    (dict(sent_at=math.inf), "sent_at must be finite"),
    (dict(committed=""), "committed must have 1.."),
    (dict(itinerary=("t1",)), "itinerary[0] must be a Visit"),
])
def test_dataclasses_validate_themselves(kw, fragment):
    with pytest.raises(ValueError) as e:
        proposal(**kw)
    assert fragment in str(e.value)


@pytest.mark.parametrize("kw, fragment", [
    (dict(constraints="abc"), "constraints must be empty or 16 lowercase hex"),
    (dict(constraints="0123456789ABCDEF"), "constraints must be empty or 16 lowercase hex"),
    (dict(constraints=None), "constraints must be empty or 16"),
    (dict(revision=-1), "revision must be >= 0"),
    (dict(revision=1.0), "revision must be an integer"),
])
def test_state_revision_and_zone_digest_are_checked(kw, fragment):
    with pytest.raises(ValueError) as e:
        state(**kw)
    assert fragment in str(e.value)


@pytest.mark.parametrize("echo, fragment", [
    ([(2, 5.0, True)], "echo[0].held must be a number"),
    ([(2, 5.0, 0.1), (3, float("nan"), 0.1)], "echo[1].t must be finite"),
    ([(2, 5.0, -0.1)], "echo[0].held must be >= 0"),
    ([(2.0, 5.0, 0.1)], "echo[0].vehicle must be an integer"),
    ([(-2, 5.0, 0.1)], "echo[0].vehicle must be >= 0"),
    ([(2, 5.0)], "echo[0] must be a [vehicle, t, held] triple"),
    ([(v, 5.0, 0.1) for v in range(65)], "at most 64"),
])
def test_state_echoes_are_checked_entry_by_entry(echo, fragment):
    with pytest.raises(ValueError) as e:
        state(echo=echo)
    assert fragment in str(e.value)


def test_state_echoes_of_a_full_fleet_round_trip_as_floats():
    msg = state(echo=[[v, 100 + v, 0] for v in range(1, 17)])  # ints and lists, as msgpack may hand them over
    assert msg.echo == tuple((v, float(100 + v), 0.0) for v in range(1, 17))
    assert all(type(t) is float and type(held) is float for _, t, held in msg.echo)
    assert decode(encode(msg)) == msg


@pytest.mark.parametrize("seen, fragment", [
    ([3, True], "seen[1] must be a step"),
    ([3, 4.0], "seen[1] must be a step"),
    ([-1], "seen[0] must be a step"),
    ([2**41], "seen[0] must be a step"),
    ("123", "seen must be a list"),
    ([0] * 501, "at most 500"),
])
def test_state_seen_steps_are_checked_entry_by_entry(seen, fragment):
    with pytest.raises(ValueError) as e:
        state(seen=seen)
    assert fragment in str(e.value)


def test_state_seen_of_the_largest_mission_round_trips_and_an_older_sender_may_leave_it_out():
    from agentd.model.bounds import MAX_TARGETS
    from agentd.wire import MAX_SEEN

    assert MAX_SEEN == MAX_TARGETS  # one state can carry every target of any mission
    msg = state(seen=list(range(MAX_TARGETS)))
    assert decode(encode(msg)) == msg and msg.seen == tuple(range(MAX_TARGETS))
    body = to_body(state())
    del body["seen"]
    assert decode(raw("state", body)).seen == ()


def test_constraint_sets_hold_only_byte_strings_and_not_too_many():
    with pytest.raises(ValueError, match="commands\\[1\\] must be bytes"):
        ConstraintSet(vehicle=1, revision=0, commands=(b"", "text"))
    with pytest.raises(ValueError, match="at most"):
        ConstraintSet(vehicle=1, revision=0, commands=(b"",) * (MAX_CONSTRAINTS + 1))
    body = {"vehicle": 1, "revision": 0, "commands": [b"ok", 7]}
    assert reason_of(raw("constraints", body)) == "bad_field"
    assert reason_of(raw("constraints", {**body, "commands": [b"ok"]}, sender=2)) == "sender_mismatch"


def test_command_target_vehicle():
    ok = dict(revision=1, kind="rtl", args={}, issued_at=0.0, fleet="demo", mission_revision=None)
    assert Command(target_vehicle="all", **ok).target_vehicle == "all"
    assert Command(target_vehicle=3, **ok).target_vehicle == 3
    for bad in ("some", -1, 2.0, None):
        with pytest.raises(ValueError, match="target_vehicle"):
            Command(target_vehicle=bad, **ok)
    with pytest.raises(ValueError, match="kind must be one of"):
        Command(target_vehicle=1, revision=1, kind="selfdestruct", args={}, issued_at=0.0, fleet="demo",
                mission_revision=None)


def test_signed_types_are_not_encoded_or_decoded_unsigned():
    offer = MissionOffer(revision=1, mission={"name": "m"}, issued_at=0.0, fleet="demo")
    with pytest.raises(ValueError, match="must be signed"):
        encode(offer)
    payload = raw("mission", to_body(offer), sender="gcs")
    assert reason_of(payload) == "needs_verifier"
    assert decode_envelope(payload).sig is None  # structurally fine; the Verifier calls it unsigned


def test_a_vehicle_message_may_carry_its_vehicles_signature_and_still_decodes():
    body = to_body(state())
    payload = raw("state", body, sig=b"s" * 64, key="0123456789abcdef")  # checked by the daemon (PeerKeys), not here
    env = decode_envelope(payload)
    assert env.sig == b"s" * 64 and env.key == "0123456789abcdef" and env.signed_bytes == canonical("state", body)
    assert decode(payload) == state()
    assert reason_of(raw("state", body, sig=b"s" * 63, key="k")) == "bad_envelope"
    assert reason_of(raw("state", body, sig=b"s" * 64, key="")) == "bad_envelope"


def test_a_vehicle_message_may_carry_tags_for_its_peers_each_checked_in_shape():
    body = to_body(state())
    tags = [[2, b"t" * 16], [3, b"u" * 16]]
    env = decode_envelope(raw("state", body, tags=tags))
    assert env.tags == {2: b"t" * 16, 3: b"u" * 16} and env.sig is None and env.signed_bytes is None
    assert env.tagged_bytes == tag_bytes("state", body) == msgpack.packb(["state", body], use_bin_type=True)
    signed = decode_envelope(raw("state", body, tags=tags, sig=b"s" * 64, key="0123456789abcdef"))
    assert signed.tags == env.tags and signed.signed_bytes == canonical("state", body)
    for bad in ({"2": b"t" * 16}, [], [[2, b"t" * 16]] * 2, [[2, b"t" * 15]], [[-1, b"t" * 16]], [["2", b"t" * 16]],
                [[True, b"t" * 16]], [[2, "t" * 16]], [[2]], [[v, b"t" * 16] for v in range(65)]):
        assert reason_of(raw("state", body, tags=bad)) == "bad_envelope", bad
    offer = MissionOffer(revision=1, mission={"name": "m"}, issued_at=0.0, fleet="demo")
    assert reason_of(raw("mission", to_body(offer), sender="gcs", tags=tags)) == "bad_envelope"  # a GCS type: never


def test_a_state_link_key_is_32_bytes_or_nil_and_an_older_sender_may_leave_it_out():
    assert decode(encode(state(kx=b"k" * 32))).kx == b"k" * 32
    body = to_body(state())
    del body["kx"]
    assert decode(raw("state", body)).kx is None
    for bad in (b"k" * 31, "k" * 32, 32):
        with pytest.raises(ValueError, match="kx"):
            state(kx=bad)


@pytest.mark.parametrize("payload, reason", [
    (b"", "not_msgpack"),
    (b"\xc1", "not_msgpack"),  # never-used msgpack byte
    (msgpack.packb({"v": 1}) + b"\x00", "not_msgpack"),  # trailing data
    (msgpack.packb([1, 2]), "bad_envelope"),
    (raw("proposal", {}, v=2), "bad_version"),
    (raw("proposal", {}, v="1"), "bad_version"),
    (msgpack.packb({"type": "proposal", "from": 1, "body": {}}), "bad_version"),
    (raw("teleport", {}), "unknown_type"),
    (raw(5, {}), "unknown_type"),
    (raw("observation", {"vehicle": 1, "target": "t", "t": 1.0}), "bad_field"),  # missing seq
    (raw("observation", {"vehicle": 1, "target": "t", "t": 1.0, "seq": 0, "x": 1}), "bad_field"),
    (raw("observation", {"vehicle": 1, "target": "t", "t": "1.0", "seq": 0}), "bad_field"),
    (raw("observation", {"vehicle": 1, "target": "t", "t": float("nan"), "seq": 0}), "bad_field"),
    (raw("observation", {"vehicle": 1, "target": 7, "t": 1.0, "seq": 0}), "bad_field"),
    (raw("observation", {"vehicle": 2, "target": "t", "t": 1.0, "seq": 0}, sender=1), "sender_mismatch"),
    (raw("observation", {"vehicle": 1, "target": "t", "t": 1.0, "seq": 0}, extra=1), "bad_envelope"),
    (raw("observation", {"vehicle": 1, "target": "t", "t": 1.0, "seq": 0}, sender=None), "bad_envelope"),
    (raw("observation", [1, 2]), "bad_field"),
    (raw("status_reply", {"vehicle": 1, "t": 0.0, "status": {"x": float("inf")}}), "bad_field"),
    (raw("status_reply", {"vehicle": 1, "t": 0.0, "status": []}), "bad_field"),
    (msgpack.packb({"v": 1, "type": "status_reply", "from": 1,
                    "body": {"vehicle": 1, "t": 0.0, "status": {1: 2}}}, strict_types=False), "not_msgpack"),
    (raw("proposal", {**to_body(proposal(vehicle=1)), "itinerary": [["t1"]]}), "bad_field"),
    (raw("proposal", {**to_body(proposal(vehicle=1)), "itinerary": "t1"}), "bad_field"),
    (raw("state", {**to_body(state()), "position": [1.0, 2.0, 3.0]}), "bad_field"),
    (raw("state", {**to_body(state()), "position": [1.0, None]}), "bad_field"),
    (raw("status_query", {}, sig=b"x" * 64, key="k"), "bad_envelope"),
    (b"\x00" * (MAX_PAYLOAD + 1), "oversize"),
])
def test_malformed_payloads_are_rejected_with_a_reason(payload, reason):
    assert reason_of(payload) == reason


def test_reasons_are_readable():
    with pytest.raises(PeerProtocolError, match=r"bad_field: observation: missing field\(s\) seq"):
        decode(raw("observation", {"vehicle": 1, "target": "t", "t": 1.0}))
    with pytest.raises(PeerProtocolError, match="schema version 2 is not supported"):
        decode(raw("proposal", {}, v=2))


def test_deep_and_ext_values_in_free_form_maps():
    deep: object = 1
    for _ in range(40):
        deep = {"a": deep}
    assert reason_of(raw("status_reply", {"vehicle": 1, "t": 0.0, "status": deep})) == "bad_field"
    ext = msgpack.ExtType(5, b"xx")
    assert reason_of(raw("status_reply", {"vehicle": 1, "t": 0.0, "status": {"e": ext}})) == "bad_field"
    assert reason_of(b"\x91" * 5000) == "not_msgpack"  # nesting past the unpacker's stack


def test_encode_refuses_oversize_messages():
    big = StatusReply(vehicle=1, t=0.0, status={"blob": b"x" * MAX_PAYLOAD})
    with pytest.raises(ValueError, match="over the"):
        encode(big)


def test_canonical_is_key_order_independent():
    assert canonical("mission", {"b": 1, "a": {"y": 2, "x": 3}}) == canonical("mission", {"a": {"x": 3, "y": 2}, "b": 1})


# --- fuzzing: whatever arrives, decode returns a message or raises PeerProtocolError ---

def _decode_or_reject(payload: bytes) -> None:
    try:
        decode(payload)
    except PeerProtocolError:
        pass


def test_random_bytes_and_truncations():
    rng = random.Random(1234)
    for _ in range(3000):
        _decode_or_reject(bytes(rng.randrange(256) for _ in range(rng.randrange(64))))
    for msg in UNSIGNED:
        good = encode(msg)
        for cut in range(len(good)):
            _decode_or_reject(good[:cut])
        for _ in range(200):  # bit flips
            b = bytearray(good)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            _decode_or_reject(bytes(b))


plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(type_=st.sampled_from(["proposal", "observation", "state", "mission", "command", "status_query",
                              "status_reply", "x"]),
       body=plain, sender=plain)
def test_type_confusion(type_, body, sender):
    _decode_or_reject(msgpack.packb({"v": 1, "type": type_, "from": sender, "body": body}, use_bin_type=True))


@settings(max_examples=200, deadline=None)
@given(msg=st.sampled_from(UNSIGNED), field=st.integers(0, 20), value=plain)
def test_one_field_replaced_by_anything(msg, field, value):
    body = to_body(msg)
    if not body:
        return
    name = sorted(body)[field % len(body)]
    body[name] = value
    _decode_or_reject(msgpack.packb({"v": 1, "type": msg.TYPE, "from": getattr(msg, "vehicle", 1), "body": body},
                                    use_bin_type=True))


@pytest.mark.parametrize("build, fragment", [
    (lambda: proposal(itinerary=(Visit(target="t4", eta=-1.0),)), "visit.eta must be in [0"),
    (lambda: proposal(itinerary=(Visit(target="t4", eta=1e300),)), "visit.eta must be in [0"),
    (lambda: proposal(sent_at=-1e300), "sent_at must be in"),
    (lambda: proposal(round=10**6), "round must be <="),
    (lambda: Observation(vehicle=3, target="t1", t=1e300, seq=1), "t must be in"),
    (lambda: Observation(vehicle=3, target="t1", t=-1e300, seq=1), "t must be in"),
    (lambda: state(t=1e12), "t must be in"),
    (lambda: state(position=(1e300, 0.0)), "position must be within"),
])
def test_implausible_values_are_refused_at_construction(build, fragment):
    with pytest.raises(ValueError, match=fragment.replace("[", r"\[")):
        build()


def test_mission_times_of_a_fleet_on_utc_are_plausible():
    """With ``--clock-epoch 0`` (a real fleet on GPS-disciplined UTC) mission time is the UNIX time: accepted."""
    now = time.time()
    assert proposal(sent_at=now, itinerary=(Visit(target="t4", eta=now + 60.0),)).sent_at == now
    assert Observation(vehicle=3, target="t1", t=now, seq=1).t == now
    assert state(t=now * 5).t == now * 5  # and a SITL fleet at x5 on that clock
    assert decode(encode(state(t=now))).t == now


def test_a_negative_eta_is_refused_at_decode_with_a_reason():
    body = to_body(proposal())
    body["itinerary"] = [["t4", -5.0]]
    assert reason_of(raw("proposal", body, sender=2)) == "bad_field"
    body["itinerary"] = [["t4", 12.5]]
    assert decode(raw("proposal", body, sender=2)).itinerary[0].eta == 12.5


def test_canonical_bytes_sort_every_map_and_keep_every_list() -> None:
    """What signatures cover must not change with how the sender ordered its maps (or used tuples for lists)."""
    from collections import OrderedDict

    body = {"b": [1, (2.5, "x"), {"z": None, "a": True}], "a": OrderedDict([("y", b"\x00"), ("c", [])])}
    expected = msgpack.packb(["t", {"a": {"c": [], "y": b"\x00"}, "b": [1, [2.5, "x"], {"a": True, "z": None}]}],
                             use_bin_type=True)
    assert canonical("t", body) == expected
    assert canonical("t", dict(reversed(list(body.items())))) == expected


def test_state_period_stretches_past_eight_vehicles() -> None:
    """A daemon hears at most STATE_RATE_BUDGET peer states a second: 2 Hz up to 8 vehicles, then slower."""
    assert [wire.state_period_s(n) for n in (1, 4, 8)] == [0.5, 0.5, 0.5]
    assert wire.state_period_s(16) == pytest.approx(15 / 14)
    assert wire.state_period_s(16, base=2.0) == 2.0  # a longer configured period is kept
    assert all((n - 1) / wire.state_period_s(n) <= wire.STATE_RATE_BUDGET + 1e-9 for n in range(1, 256))
