"""Signing GCS messages and rejecting unsigned, forged, unknown-key and replayed ones."""

from __future__ import annotations

import logging
import stat

import msgpack
import pytest

from agentd.errors import MissionError
from agentd.security import (SigningKey, Verifier, generate_keypair, key_id, load_signing_key, load_verify_keys, sign,
                             sign_message)
from agentd.wire import Command, MessageRejected, MissionOffer, encode, Observation


@pytest.fixture
def keys(tmp_path):
    priv, pub = generate_keypair(tmp_path / "keys")
    return load_signing_key(priv), load_verify_keys(tmp_path / "keys")


def mission(revision, name="m"):
    return {"revision": revision, "mission": {"name": name, "targets": [{"id": "t1", "position": [1.0, 2.0]}]},
            "issued_at": 1700000000.0, "fleet": "demo"}


def command(revision, kind="rtl"):
    return {"revision": revision, "target_vehicle": "all", "kind": kind, "args": {}, "issued_at": 1.0, "fleet": "demo",
            "mission_revision": None}


def rejected(verifier, payload):
    with pytest.raises(MessageRejected) as e:
        verifier.verify(payload)
    return e.value.reason


def test_keypair_files(tmp_path):
    priv, pub = generate_keypair(tmp_path)
    assert stat.S_IMODE(priv.stat().st_mode) == 0o600
    assert priv.read_bytes().startswith(b"-----BEGIN PRIVATE KEY-----")
    assert pub.read_bytes().startswith(b"-----BEGIN PUBLIC KEY-----")
    with pytest.raises(FileExistsError):
        generate_keypair(tmp_path)  # never silently replaces a key
    sk = load_signing_key(priv)
    assert list(load_verify_keys(pub)) == [sk.id] == [key_id(sk.public)]
    assert len(sk.id) == 16


def test_bad_key_files_name_the_file(tmp_path):
    bad = tmp_path / "x.pub"
    bad.write_text("not a key")
    with pytest.raises(MissionError, match="x.pub"):
        load_verify_keys(bad)
    (tmp_path / "empty").mkdir()
    with pytest.raises(MissionError, match="no trusted public keys"):
        load_verify_keys(tmp_path / "empty")
    with pytest.raises(MissionError, match="No such file"):
        load_verify_keys(tmp_path / "missing.pub")
    with pytest.raises(MissionError, match="x.pub"):
        load_signing_key(bad)


def test_sign_and_verify(keys):
    sk, trusted = keys
    v = Verifier(trusted, fleet="demo")
    msg = v.verify(sign("mission", mission(1), sk))
    assert isinstance(msg, MissionOffer) and msg.revision == 1 and msg.mission["name"] == "m"
    cmd = v.verify(sign("command", command(1), sk))
    assert isinstance(cmd, Command) and cmd.kind == "rtl"
    assert v.counters["accepted"] == 2
    assert v.last_revision(sk.id, "mission") == 1


def test_sign_refuses_bad_bodies_and_unsigned_types(keys):
    sk, _ = keys
    with pytest.raises(MessageRejected):
        sign("command", command(1, kind="explode"), sk)
    with pytest.raises(ValueError):
        sign("proposal", {}, sk)


def test_each_rejection_has_its_reason_and_counter(keys, tmp_path, caplog):
    sk, trusted = keys
    v = Verifier(trusted, fleet="demo")
    other = SigningKey.from_private(load_signing_key(generate_keypair(tmp_path / "other")[0]).private)
    good = sign("mission", mission(5), sk)

    env = msgpack.unpackb(good)
    unsigned = dict(env)
    del unsigned["sig"], unsigned["key"]
    tampered = dict(env, body=dict(env["body"], revision=6))
    forged = dict(env, sig=bytes(64))
    caplog.set_level(logging.INFO, logger="agentd.security")
    assert rejected(v, msgpack.packb(unsigned)) == "unsigned"
    assert rejected(v, encode(Observation(vehicle=1, target="t", t=0.0, seq=0))) == "unsigned"
    assert rejected(v, sign("mission", mission(5), other)) == "unknown_key"
    assert rejected(v, msgpack.packb(tampered)) == "bad_signature"
    assert rejected(v, msgpack.packb(forged)) == "bad_signature"
    assert rejected(v, b"\xff\x00garbage") == "malformed"
    assert v.verify(good).revision == 5
    assert rejected(v, good) == "duplicate"  # the same message again: benign, but not accepted twice
    assert rejected(v, sign("mission", mission(5, name="other"), sk)) == "replay"
    assert rejected(v, sign("mission", mission(4), sk)) == "replay"
    assert v.verify(sign("mission", mission(6), sk)).revision == 6
    assert rejected(v, sign("mission", dict(mission(7), fleet="alpha"), sk)) == "wrong_fleet"
    assert v.counters == {"accepted": 2, "malformed": 1, "unsigned": 2, "unknown_key": 1, "bad_signature": 2,
                          "wrong_fleet": 1, "replay": 2, "duplicate": 1}
    reasons = [r.reason for r in caplog.records if getattr(r, "event", None) == "security.rejected"]
    assert sorted(set(reasons)) == ["bad_signature", "duplicate", "malformed", "replay", "unknown_key", "unsigned",
                                    "wrong_fleet"]


def test_a_message_signed_for_another_fleet_is_refused_even_with_a_shared_key(keys):
    sk, trusted = keys
    demo, alpha = Verifier(trusted, fleet="demo"), Verifier(trusted, fleet="alpha")
    for_alpha = sign("command", dict(command(10), fleet="alpha"), sk)
    assert alpha.verify(for_alpha).revision == 10
    assert rejected(demo, for_alpha) == "wrong_fleet"
    with pytest.raises(MessageRejected):  # relayed copies are checked the same way
        demo.authentic(for_alpha)
    assert demo.counters["wrong_fleet"] == 2 and demo.last_revision(sk.id, "command") is None  # guard untouched
    # rewriting the fleet breaks the signature: the fleet is inside what is signed
    env = msgpack.unpackb(for_alpha)
    assert rejected(demo, msgpack.packb(dict(env, body=dict(env["body"], fleet="demo")))) == "bad_signature"
    # a body without a fleet is not a command at all
    body = command(11)
    del body["fleet"]
    with pytest.raises(MessageRejected, match="missing field"):
        sign("command", body, sk)


def test_revisions_are_tracked_per_type(keys):
    sk, trusted = keys
    v = Verifier(trusted, fleet="demo")
    v.verify(sign("mission", mission(10), sk))
    assert v.verify(sign("command", command(1), sk)).revision == 1  # commands have their own sequence
    assert rejected(v, sign("command", command(1, kind="hold"), sk)) == "replay"


def test_check_then_accept(keys):
    sk, trusted = keys
    v = Verifier(trusted, fleet="demo")
    payload = sign("mission", mission(3), sk)
    checked = v.check(payload)
    assert v.last_revision(sk.id, "mission") is None  # nothing recorded until accepted
    v.check(payload)  # still checkable: the daemon may reject the template and wait for a fixed one
    assert v.accept(checked).revision == 3
    with pytest.raises(MessageRejected):
        v.accept(checked)


def test_authentic_checks_the_signature_but_not_the_replay_guard(keys, tmp_path):
    sk, trusted = keys
    v = Verifier(trusted, fleet="demo")
    old = sign("command", command(5, kind="nfz_add"), sk)
    v.verify(sign("command", command(9), sk))
    assert rejected(v, old) == "replay"  # too old for the live path...
    relayed = v.authentic(old)  # ...but a peer relaying it shows the GCS did sign it
    assert relayed.message.revision == 5 and relayed.digest == v.authentic(old).digest
    assert v.last_revision(sk.id, "command") == 9  # nothing recorded
    other = load_signing_key(generate_keypair(tmp_path / "other")[0])
    with pytest.raises(MessageRejected) as e:
        v.authentic(sign("command", command(5, kind="nfz_add"), other))
    assert e.value.reason == "unknown_key"
    forged = msgpack.unpackb(old)
    forged["body"]["args"] = {"id": "moved"}
    with pytest.raises(MessageRejected) as e:
        v.authentic(msgpack.packb(forged))
    assert e.value.reason == "bad_signature"


def test_guard_survives_export_import(keys):
    sk, trusted = keys
    v = Verifier(trusted, fleet="demo")
    v.verify(sign("mission", mission(7), sk))
    v.verify(sign("command", command(2), sk))
    exported = v.export_guard()
    assert exported[sk.id]["mission"]["revision"] == 7
    restarted = Verifier(trusted, fleet="demo")
    restarted.import_guard(msgpack.unpackb(msgpack.packb(exported)))
    assert rejected(restarted, sign("mission", mission(7), sk)) == "duplicate"
    assert rejected(restarted, sign("mission", mission(6), sk)) == "replay"
    assert rejected(restarted, sign("command", command(2), sk)) == "duplicate"
    assert restarted.verify(sign("mission", mission(8), sk)).revision == 8
    with pytest.raises(ValueError):
        restarted.import_guard({sk.id: {"mission": {"revision": "7"}}})
    with pytest.raises(ValueError):
        restarted.import_guard({sk.id: {"proposal": {"revision": 1, "digest": ""}}})


def test_sign_message_matches_sign(keys):
    sk, trusted = keys
    offer = MissionOffer(revision=2, mission={"name": "m"}, issued_at=3, fleet="demo")
    assert Verifier(trusted, fleet="demo").verify(sign_message(offer, sk)) == offer
