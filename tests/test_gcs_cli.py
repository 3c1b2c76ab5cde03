"""The gcs commands end to end over the in-memory transport, against fake vehicles that verify signatures."""

from __future__ import annotations

import asyncio
import base64
import io
import json
import os
import stat
from dataclasses import replace
from pathlib import Path

import msgpack
import pytest
import yaml

from agentd import wire
from agentd.model.template import load_mission, mission_to_dict, parse_mission
from agentd.security import (Verifier, generate_keypair, load_signing_key, load_verify_keys, public_raw, sign_message,
                             sign_peer)
from agentd.testing import MemoryHub
from agentd.transport.keys import Keys
from gcs import commands, messages
from gcs.testing import FakeVehicle

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "missions" / "example.yaml"
K = Keys("demo")


@pytest.fixture
def key(tmp_path: Path) -> tuple[Path, Path]:
    return generate_keypair(tmp_path / "keys")


@pytest.fixture
def other_key(tmp_path: Path) -> tuple[Path, Path]:
    return generate_keypair(tmp_path / "other")


def trusting(pub: Path) -> Verifier:
    return Verifier(load_verify_keys(pub), fleet="demo")


class Ground:
    """A hub, a sniffer that records every payload under uav/**, and an opener for the GCS."""

    def __init__(self) -> None:
        self.hub = MemoryHub()
        self.opened = 0
        self.heard: list[tuple[str, bytes]] = []
        self.hub.transport("sniffer").subscribe("uav/**", lambda k, p: self.heard.append((k, p)))

    def vehicle(self, vid: int, pub: Path, **kw) -> FakeVehicle:
        return FakeVehicle(self.hub.transport(vid), K, vid, trusting(pub), **kw).start()

    async def opener(self, config):
        self.opened += 1
        return self.hub.transport(f"gcs-{self.opened}")

    async def gcs(self, *argv: str) -> tuple[int, str]:
        out = io.StringIO()
        rc = await commands.run(list(argv), opener=self.opener, out=out)
        return rc, out.getvalue()


def on_ground(body):
    """Run ``body(ground)`` on a fresh loop with a fresh Ground; return (ground, result)."""
    async def main():
        g = Ground()
        return g, await body(g)
    return asyncio.run(main())


# --- offline commands ---


def test_keygen_writes_a_private_key_0600_and_prints_its_id(tmp_path, capsys):
    assert commands.main(["keygen", str(tmp_path / "k")]) == 0
    out = capsys.readouterr().out
    private = tmp_path / "k" / "gcs.key"
    assert stat.S_IMODE(os.stat(private).st_mode) == 0o600
    kid = next(iter(load_verify_keys(tmp_path / "k" / "gcs.pub")))
    assert f"key id {kid}" in out
    assert commands.main(["keygen", str(tmp_path / "k")]) == 1  # never clobbers a key silently
    assert "already exists" in capsys.readouterr().err
    assert commands.main(["keygen", str(tmp_path / "k"), "--force"]) == 0


def test_keygen_for_a_vehicle_prints_the_mission_key_line(tmp_path, capsys):
    assert commands.main(["keygen", str(tmp_path / "k"), "--vehicle", "3"]) == 0
    out = capsys.readouterr().out
    private = tmp_path / "k" / "vehicle-3.key"
    assert stat.S_IMODE(os.stat(private).st_mode) == 0o600 and "agentd --vehicle-key" in out
    line = next(x for x in out.splitlines() if x.startswith("mission entry:"))
    key = line.split("key: ")[1].rstrip("}")
    data = mission_to_dict(load_mission(EXAMPLE))
    for v in data["vehicles"]:
        v["key"] = key if v["id"] == 3 else "ed25519:" + base64.b64encode(bytes([v["id"]]) * 32).decode()
    mission = parse_mission(data, source="keyed")  # the printed line is what the template takes
    assert mission.vehicle_keys()[3] == public_raw(load_signing_key(private).public)
    assert commands.main(["keygen", str(tmp_path / "k"), "--vehicle", "3"]) == 1  # never clobbers a key
    assert commands.main(["keygen", str(tmp_path / "k"), "--vehicle", "0"]) == 2
    assert "--vehicle" in capsys.readouterr().err


def test_validate_summarises_the_mission(capsys):
    assert commands.main(["validate", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    for part in ("'example'", "8 targets", "4 vehicles", "1 no-fly zone (block-a", "1 threat (crowd",
                 "t_w 60 s", "v0 15 m/s"):
        assert part in out.replace("\n", " ")


def test_usage_errors_exit_2(capsys):
    assert commands.main([]) == 2
    assert commands.main(["upload", str(EXAMPLE)]) == 2  # --key is required
    assert "--key" in capsys.readouterr().err
    assert commands.main(["--help"]) == 0


# --- upload ---


def test_bad_yaml_exits_2_names_file_and_path_and_sends_nothing(tmp_path, key, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(EXAMPLE.read_text().replace("position: [200, 150]", "position: [200, north]"))
    async def go(g):
        g.vehicle(1, key[1])
        return await g.gcs("upload", str(bad), "--key", str(key[0]))

    g, (rc, _) = on_ground(go)
    err = capsys.readouterr().err
    assert rc == 2
    line = 1 + EXAMPLE.read_text().split("position: [200, 150]")[0].count("\n")
    assert f"{bad}:{line}: targets[0].position[1]: expected a number" in err
    assert g.opened == 0 and g.heard == []


def test_broken_yaml_syntax_names_the_line(tmp_path, key, capsys):
    bad = tmp_path / "broken.yaml"
    bad.write_text("name: x\nroi: [[0, 0], [1, 0]\n")
    assert commands.main(["upload", str(bad), "--key", str(key[0])]) == 2
    assert f"{bad}: invalid YAML at line" in capsys.readouterr().err


def test_upload_is_verifiable_and_reports_which_vehicles_run_it(key, other_key):
    async def go(g):
        fleet = [g.vehicle(v, key[1], revision=1) for v in (1, 2, 3)]
        stranger = g.vehicle(4, other_key[1], revision=1)  # trusts another GCS only
        rc, out = await g.gcs("--timeout", "1.5", "upload", str(EXAMPLE), "--key", str(key[0]))
        return rc, out, fleet, stranger

    g, (rc, out, fleet, stranger) = on_ground(go)
    assert rc == 0
    offer = fleet[0].missions[0]
    assert all(v.missions == [offer] for v in fleet)
    assert parse_mission(offer.mission, source="t").targets == load_mission(EXAMPLE).targets
    assert stranger.missions == [] and stranger.rejected == ["unknown_key"]
    rev = offer.revision
    for v in (1, 2, 3):
        assert f"vehicle {v}: runs revision {rev}" in out
    assert "vehicle 4: still on revision 1 (its verifier refused: unknown_key ×1)" in out
    assert f"3 of 4 vehicles run revision {rev}" in out


def test_upload_exits_1_when_no_vehicle_takes_it(key, other_key, capsys):
    async def go(g):
        g.vehicle(1, other_key[1])
        return await g.gcs("--timeout", "0.6", "upload", str(EXAMPLE), "--key", str(key[0]))

    g, (rc, out) = on_ground(go)
    assert rc == 1
    assert "0 of 4 vehicles" in out
    assert "no vehicle took mission revision" in capsys.readouterr().err


def test_upload_revisions_increase_so_the_vehicle_takes_each(key):
    async def go(g):
        v = g.vehicle(1, key[1])
        for _ in range(2):
            rc, _ = await g.gcs("--timeout", "0.6", "upload", str(EXAMPLE), "--key", str(key[0]))
        return rc, v

    g, (rc, v) = on_ground(go)
    assert rc == 0 and v.rejected == []
    assert len(v.missions) == 2 and v.missions[1].revision > v.missions[0].revision


def test_an_older_explicit_revision_is_reported_as_ignored(key):
    async def go(g):
        v = g.vehicle(1, key[1], revision=1)
        first = await g.gcs("--timeout", "0.6", "upload", str(EXAMPLE), "--key", str(key[0]))
        second = await g.gcs("--timeout", "0.6", "upload", str(EXAMPLE), "--key", str(key[0]), "--revision", "5")
        return first, second, v

    g, ((rc1, _), (rc2, out2), v) = on_ground(go)
    assert rc1 == 0 and rc2 == 1
    assert v.rejected == ["replay"]
    assert f"vehicle 1: runs a newer revision {v.missions[0].revision}; this upload was ignored" in out2


# --- status and watch ---


def test_status_prints_the_table_and_survives_missing_fields_and_garbage(key, capsys):
    async def go(g):
        g.vehicle(1, key[1], revision=9)
        g.vehicle(2, key[1], status=lambda v: {"vehicle": 2, "counters": "odd", "position": [1.0]})
        g.hub.transport("liar").queryable(K.status(7), lambda k, p: b"\x93not an envelope")
        return await g.gcs("status")

    g, (rc, out) = on_ground(go)
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "fleet demo: 2 vehicles; mission fake rev 9 ×1, no mission ×1"
    header = lines[1].split()
    assert header == ["VEHICLE", "MODE", "INTENTION", "COMMITTED", "FUEL", "POSITION", "EPOCH", "DL-MISSES",
                      "VIOL", "PREEMPT", "DROPPED", "RND-TIMEOUTS", "INCOMPLETE", "LINK", "RTT", "ZONES", "FLAGS"]
    assert lines[2].split() == ["1", "AUTO.MISSION", "planning", "gate", "99.5", "10,5", "@60m", "7", "1", "0", "4",
                                "2", "3", "-", "-", "-", "crane,fence", "-"]
    assert lines[3].split() == ["2"] + ["-"] * 16
    assert "uav/demo/v/7/status: reply dropped" in capsys.readouterr().err


def test_status_json_gives_the_raw_dicts(key):
    async def go(g):
        g.vehicle(3, key[1], revision=4)
        return await g.gcs("status", "--json")

    g, (rc, out) = on_ground(go)
    doc = json.loads(out)
    assert rc == 0 and [d["vehicle"] for d in doc] == [3] and doc[0]["counters"]["rounds_timed_out"] == 3


def test_status_without_an_answer_exits_1(key, capsys):
    async def go(g):
        g.vehicle(1, key[1])  # fleet demo; we ask fleet other, with the option after the subcommand
        return await g.gcs("status", "--fleet", "other", "--timeout", "0.3")

    g, (rc, out) = on_ground(go)
    assert rc == 1 and out.startswith("fleet other: no vehicle answered")
    assert "no vehicle of fleet 'other' answered" in capsys.readouterr().err


def test_watch_appends_tables_when_not_a_tty(key):
    async def go(g):
        g.vehicle(1, key[1])
        return await g.gcs("watch", "--interval", "0.2", "--duration", "0.9")

    g, (rc, out) = on_ground(go)
    assert rc == 0
    assert "\x1b[" not in out
    assert 3 <= out.count("VEHICLE  MODE") <= 6


# --- status and watch with vehicle identity: a reply counts only if the vehicle it names signed it ---


def keyed_example(tmp_path):
    """Vehicle keys 1..4, and the example mission listing them (revision 5)."""
    ids = {v: load_signing_key(generate_keypair(tmp_path / "ids", f"vehicle-{v}")[0]) for v in (1, 2, 3, 4)}
    m = load_mission(EXAMPLE)
    return ids, replace(m, revision=5, vehicles=tuple(replace(v, key=public_raw(ids[v.id].public)) for v in m.vehicles))


def reply(vid, key=None, t=0.0, **status):
    """A status reply for vehicle ``vid`` that is not what the vehicle said; signed with ``key`` if given."""
    msg = wire.StatusReply(vehicle=vid, t=t, status={"vehicle": vid, "mode": "FORGED", "revision": 5, **status})
    return sign_peer(msg, key) if key is not None else wire.encode(msg)


def answer(g, name, vid, payload):
    g.hub.transport(name).queryable(K.status(vid), lambda k, p: payload)


def offered(mission, signer):
    return sign_message(messages.mission_offer(mission, mission.revision, 0.0, "demo"), signer)


@pytest.mark.parametrize("trust", ["private key", "public key", "mission file"])
def test_with_vehicle_keys_status_shows_only_the_replies_each_vehicle_signed(tmp_path, key, trust, capsys):
    ids, mission = keyed_example(tmp_path)
    path = tmp_path / "keyed.yaml"
    path.write_text(yaml.safe_dump(mission_to_dict(mission)))
    stranger = load_signing_key(generate_keypair(tmp_path / "stranger")[0])
    option = {"private key": ["--key", str(key[0])], "public key": ["--key", str(key[1])],
              "mission file": ["--mission", str(path)]}[trust]
    tampered = msgpack.unpackb(sign_peer(wire.StatusReply(vehicle=2, t=0.0, status={"vehicle": 2}), ids[2]))
    tampered["body"]["status"] = {"vehicle": 2, "mode": "FORGED", "counters": {"deadline_misses": 0}}

    async def go(g):
        for v in (1, 2):  # the genuine vehicles: they serve the signed mission and sign their replies
            g.vehicle(v, key[1], revision=5, key=ids[v]).mission_envelope = offered(mission, load_signing_key(key[0]))
        # a mission listing no vehicle keys (identity off) signed by someone else: refused, identity stays on
        unkeyed = replace(mission, revision=9, vehicles=load_mission(EXAMPLE).vehicles)
        g.hub.transport("downgrade").queryable(K.mission(), lambda k, p: offered(unkeyed, stranger))
        answer(g, "f1", 1, reply(1))  # unsigned
        answer(g, "f2", 2, reply(2, ids[3]))  # vehicle 3 speaking for vehicle 2
        answer(g, "f3", 2, msgpack.packb(tampered, use_bin_type=True))  # vehicle 2's signature, another body
        answer(g, "f4", 3, reply(3, stranger))  # vehicle 3 of the mission, which is not flying
        answer(g, "f5", 7, reply(7, stranger))  # not in the mission at all
        return await g.gcs("status", *option)

    g, (rc, out) = on_ground(go)
    err = capsys.readouterr().err
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0] == "fleet demo: 2 vehicles; mission fake rev 5 ×2", out
    assert [ln.split()[:2] for ln in lines[2:]] == [["1", "AUTO.MISSION"], ["2", "AUTO.MISSION"]]
    assert "FORGED" not in out
    for words in ("uav/demo/v/1/status: reply dropped (unsigned: status_reply of vehicle 1 carries no signature",
                  "uav/demo/v/2/status: reply dropped (wrong_key: status_reply of vehicle 2 is signed with vehicle "
                  "3's key)",
                  "uav/demo/v/2/status: reply dropped (bad_signature: status_reply of vehicle 2: signature does not",
                  f"uav/demo/v/3/status: reply dropped (wrong_key: status_reply of vehicle 3 is signed with key "
                  f"{stranger.id}, which the mission does not list)",
                  "uav/demo/v/7/status: reply dropped (unknown_vehicle: status_reply of vehicle 7: the mission lists "
                  "no such vehicle)"):
        assert f"gcs: warning: {words}" in err, err
    assert err.count("reply dropped") == 5 and "unverified" not in err and "Traceback" not in err
    if trust != "mission file":
        assert f"mission dropped (unknown_key: mission revision 9 signed by untrusted key {stranger.id})" in err


def test_watch_with_vehicle_keys_drops_the_forged_replies_every_round(tmp_path, key, capsys):
    ids, mission = keyed_example(tmp_path)

    async def go(g):
        g.vehicle(1, key[1], revision=5, key=ids[1]).mission_envelope = offered(mission, load_signing_key(key[0]))
        answer(g, "forger", 1, reply(1, ids[2]))
        return await g.gcs("watch", "--key", str(key[1]), "--interval", "0.2", "--duration", "0.9")

    g, (rc, out) = on_ground(go)
    err = capsys.readouterr().err
    rounds = out.count("VEHICLE  MODE")
    assert rc == 0 and rounds >= 3 and "FORGED" not in out and out.count("\n1 ") == rounds, out
    assert err.count("wrong_key: status_reply of vehicle 1 is signed with vehicle 2's key") == rounds, err


@pytest.mark.parametrize("forger_first", [True, False])
def test_of_two_genuine_replies_of_a_vehicle_the_older_is_a_replay(tmp_path, key, forger_first, capsys):
    ids, mission = keyed_example(tmp_path)
    recorded = reply(1, ids[1], t=10.0)  # what vehicle 1 really said at t=10, played again

    async def go(g):
        if forger_first:
            answer(g, "forger", 1, recorded)
        v = g.vehicle(1, key[1], revision=5, key=ids[1])
        v.t, v.mission_envelope = 50.0, offered(mission, load_signing_key(key[0]))
        if not forger_first:
            answer(g, "forger", 1, recorded)
        return await g.gcs("status", "--json", "--key", str(key[0]))

    g, (rc, out) = on_ground(go)
    (doc,) = json.loads(out)
    assert rc == 0 and doc["mode"] == "AUTO.MISSION", doc
    assert "reply dropped (replayed: vehicle 1 signed it at t=10, and another reply at t=50)" in capsys.readouterr().err


def test_without_a_trusted_mission_status_says_once_that_the_replies_are_unverified(tmp_path, key, capsys):
    ids, _ = keyed_example(tmp_path)

    async def go(g):
        g.vehicle(1, key[1], key=ids[1])  # a fleet with vehicle identity: its replies are signed
        answer(g, "forger", 2, reply(2))  # shown: nothing to check it against
        plain = await g.gcs("watch", "--interval", "0.2", "--duration", "0.7")
        served_none = await g.gcs("status", "--key", str(key[0]))
        return plain, served_none

    g, ((rc1, out1), (rc2, out2)) = on_ground(go)
    err = capsys.readouterr().err
    assert rc1 == rc2 == 0 and "FORGED" in out1 and "FORGED" in out2
    assert err.count("status replies unverified") == 2, err  # once for the whole watch, once for the status
    assert "unverified, anyone on the network could answer as a vehicle: give --key" in err
    assert "no vehicle served a mission signed by --key (a fleet started from mission files serves none: give " \
           "--mission FILE)" in err


def test_a_fleet_without_vehicle_identity_gets_no_unverified_warning(tmp_path, key, capsys):
    """Nothing is signed, so nothing could be checked: plain ``gcs status`` prints as it always did."""
    async def go(g):
        g.vehicle(1, key[1])
        return await g.gcs("status")

    g, (rc, out) = on_ground(go)
    err = capsys.readouterr().err
    assert rc == 0 and "AUTO.MISSION" in out and "unverified" not in err, err


def test_with_a_mission_listing_no_vehicle_keys_status_is_unchanged(tmp_path, key, capsys):
    async def go(g):
        v = g.vehicle(1, key[1], revision=5)
        v.mission_envelope = offered(replace(load_mission(EXAMPLE), revision=5), load_signing_key(key[0]))
        answer(g, "other", 7, reply(7))  # any well-formed reply is shown, as before identity
        return await g.gcs("status", "--key", str(key[0]))

    g, (rc, out) = on_ground(go)
    err = capsys.readouterr().err
    assert rc == 0 and [ln.split()[:2] for ln in out.splitlines()[2:]] == [["1", "AUTO.MISSION"], ["7", "FORGED"]]
    assert "dropped" not in err and "unverified" not in err, err


def test_a_bad_trust_key_file_exits_2_before_any_session(tmp_path, capsys):
    bogus = tmp_path / "gcs.pub"
    bogus.write_text("not a key")
    g, (rc, _) = on_ground(lambda g: g.gcs("status", "--key", str(bogus)))
    err = capsys.readouterr().err
    assert rc == 2 and f"{bogus}: expected the GCS's Ed25519 key: its private key (gcs.key) or public key" in err
    assert g.opened == 0


# --- commands ---


POLY = "100,100 140,100 140,150"


@pytest.mark.parametrize("argv, addressed, kind, args", [
    (["rtl"], "all", "rtl", {}),
    (["hold", "--vehicle", "2"], 2, "hold", {}),
    (["resume", "--vehicle", "all"], "all", "resume", {}),
    (["nfz", "add", "--id", "crane", "--polygon", POLY, "--vehicle", "2"], 2, "nfz_add",
     {"id": "crane", "polygon": [[100.0, 100.0], [140.0, 100.0], [140.0, 150.0]]}),
    (["threat", "add", "--id", "fire", "--polygon", POLY, "--penalty", "0.2"], "all", "threat_add",
     {"id": "fire", "polygon": [[100.0, 100.0], [140.0, 100.0], [140.0, 150.0]], "penalty": 0.2}),
    (["nfz", "remove", "--id", "crane"], "all", "nfz_remove", {"id": "crane"}),
    (["threat", "remove", "--id", "fire", "--vehicle", "1"], 1, "threat_remove", {"id": "fire"}),
    (["goal", "weighted", "--w-time", "0.5"], "all", "goal",
     {"kind": "weighted", "w_eci": 1.0, "w_time": 0.5, "w_threat": 0.0}),
    (["goal", "min_threat"], "all", "goal", {"kind": "min_threat"}),
])
def test_commands_are_signed_and_go_to_the_addressed_vehicles(key, argv, addressed, kind, args):
    async def go(g):
        vs = [g.vehicle(v, key[1]) for v in (1, 2)]
        rc, out = await g.gcs(*argv, "--key", str(key[0]))
        return rc, out, vs

    g, (rc, out, vs) = on_ground(go)
    assert rc == 0, out
    got = {v.vehicle: v.commands for v in vs}
    expected_vehicles = [1, 2] if addressed == "all" else [addressed]
    for vid, cmds in got.items():
        if vid in expected_vehicles:
            (key_expr, cmd), = cmds
            assert key_expr == K.cmd(addressed) and cmd.kind == kind and cmd.args == args
            assert cmd.target_vehicle == addressed
        else:
            assert cmds == []
    assert f"published on {K.cmd(addressed)}" in out


def test_command_to_an_absent_vehicle_exits_1(key, capsys):
    async def go(g):
        g.vehicle(1, key[1])
        return await g.gcs("--timeout", "0.3", "rtl", "--vehicle", "3", "--key", str(key[0]))

    g, (rc, out) = on_ground(go)
    assert rc == 1 and "vehicles alive: none" in out
    assert "vehicle 3 was seen alive" in capsys.readouterr().err


def test_commands_are_bound_to_the_highest_mission_revision_the_fleet_flies(key, capsys):
    async def go(g):
        vs = [g.vehicle(1, key[1], revision=5), g.vehicle(2, key[1], revision=7)]
        rc, out = await g.gcs("rtl", "--key", str(key[0]))
        return rc, out, vs

    g, (rc, out, vs) = on_ground(go)
    assert rc == 0, out
    assert [c.mission_revision for v in vs for _, c in v.commands] == [7, 7]
    assert "for mission revision 7" in out
    assert "vehicle 1 flies mission revision 5, not 7: it will refuse this command" in capsys.readouterr().err


@pytest.mark.parametrize("option, bound", [("3", 3), ("any", None)])
def test_mission_revision_overrides_the_current_one(key, option, bound):
    async def go(g):
        v = g.vehicle(1, key[1], revision=7)
        rc, out = await g.gcs("hold", "--mission-revision", option, "--key", str(key[0]))
        return rc, out, v

    g, (rc, out, v) = on_ground(go)
    assert rc == 0 and [c.mission_revision for _, c in v.commands] == [bound], out
    assert ("for any mission revision" if bound is None else f"for mission revision {bound}") in out


def test_a_command_is_not_sent_when_no_vehicle_says_which_revision_it_flies(key, capsys):
    async def go(g):
        g.vehicle(1, key[1], status=lambda v: {"vehicle": 1, "mission": None, "revision": 0})  # no mission yet
        return await g.gcs("--timeout", "0.5", "rtl", "--key", str(key[0]))

    g, (rc, _) = on_ground(go)
    err = capsys.readouterr().err
    assert rc == 1 and "said which mission revision it flies" in err and "--mission-revision" in err
    assert "Traceback" not in err
    assert not [k for k, _ in g.heard if "/gcs/cmd/" in k]  # nothing was published


@pytest.mark.parametrize("argv, message", [
    (["nfz", "add", "--id", "z", "--polygon", "0,0 1,x 2,2"], "--polygon: point 2"),
    (["nfz", "add", "--id", "z", "--polygon", "0,0 10,10 10,0 0,10"], "nfz add: polygon"),
    (["threat", "add", "--id", "z", "--polygon", POLY, "--penalty", "-2"], "threat add: penalty"),
    (["nfz", "remove", "--id", ""], "nfz remove: id"),
    (["rtl", "--vehicle", "zero"], "--vehicle"),
    (["goal", "min_eci", "--w-eci", "2"], "--w-eci: weights apply only"),
    (["--timeout", "-1", "rtl"], "--timeout"),
    (["--connect", "localhost", "rtl"], "--connect"),
    (["rtl", "--mission-revision", "-1"], "--mission-revision: expected a mission revision"),
    (["hold", "--mission-revision", "latest"], "--mission-revision: expected a mission revision"),
])
def test_bad_command_input_exits_2_and_opens_nothing(key, capsys, argv, message):
    g, (rc, _) = on_ground(lambda g: g.gcs(*argv, "--key", str(key[0])))
    assert rc == 2
    assert message in capsys.readouterr().err
    assert g.opened == 0 and g.heard == []


def test_a_key_file_that_is_not_a_key_exits_2(tmp_path, capsys):
    bogus = tmp_path / "gcs.key"
    bogus.write_text("not a key")
    g, (rc, _) = on_ground(lambda g: g.gcs("hold", "--key", str(bogus)))
    assert rc == 2 and f"{bogus}: cannot load an Ed25519 private key" in capsys.readouterr().err
    assert g.opened == 0


def test_global_options_before_and_after_the_subcommand_combine():
    args = commands.build_parser().parse_args(
        ["--connect", "tcp/127.0.0.1:1", "--fleet", "a", "status", "--connect", "tcp/127.0.0.1:2", "--timeout", "2"])
    cfg = commands.config_of(args)
    assert cfg.fleet == "a" and cfg.timeout_s == 2.0
    assert cfg.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")
    assert wire.SCHEMA_VERSION == 1  # the envelope the fakes check is the current one
