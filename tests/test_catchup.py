"""Which relayed zones a vehicle takes from a peer's constraint set, and the digest vehicles compare.

The catch-up rules in isolation: a peer relays signed GCS commands; the vehicle
checks each signature itself and takes only zone commands addressed to it,
signed no earlier than its mission, for the revision it flies, once. The
multi-process behaviour (a vehicle cut off, a replacement airframe) is in
tests/test_fleet.py.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agentd import wire
from agentd.daemon.catchup import Catchup, active_zones, constraint_digest
from agentd.daemon.inbound import Inbound
from agentd.daemon.zones import ZoneCommands
from agentd.daemon.perceptions import ZonesLifted
from agentd.errors import MissionError, PeerProtocolError
from agentd.model.template import parse_no_fly_zone, parse_threat
from agentd.security import Verifier, generate_keypair, load_signing_key, load_verify_keys, sign
from agentd.store import StateStore

SQUARE = [[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]]


class _Mission:
    """A mission as these rules read it: one listing no vehicle keys (peer messages unsigned; tests/test_identity.py)."""

    vehicles: tuple[object, ...] = ()

    def vehicle_keys(self) -> dict[int, bytes]:
        return {}


@dataclass
class _Beliefs:
    revision: int = 3
    mission: object | None = _Mission()


class Vehicle(Inbound, Catchup):
    """The few agent attributes the catch-up rules read, around a real verifier and state store."""

    def __init__(self, verifier: Verifier, store: StateStore, *, vid: int = 2, issued_at: float | None = 1000.0) -> None:
        self.vid, self.verifier, self.store = vid, verifier, store
        self.vehicle_key = None  # unkeyed mission: nothing signed
        self.beliefs = _Beliefs()
        self.counters = {"rejected_gcs": 0, "dropped_messages": 0}
        self.zone_commands = ZoneCommands(template={("nfz", "block-a")})
        self._mission_issued_at = issued_at
        self.zones: list[str] = []  # what the beliefs would hold: added, minus lifted
        self.queue = self

    def put_nowait(self, perception: ZonesLifted) -> None:  # the agent's queue: only lifts come this way here
        self.zones = [z for z in self.zones if z not in perception.no_fly_zones | perception.threats]

    def _add_constraint(self, kind: str, args: dict[str, Any]) -> None:
        zone = parse_no_fly_zone(args, source="t") if kind == "nfz_add" else parse_threat(args, source="t")
        self.zones.append(zone.id)

    def _drop(self, what: str, error: Exception | str, reason: str | None = None) -> None:
        self.counters["dropped_messages"] += 1


@pytest.fixture
def gcs_key(tmp_path):
    priv, _ = generate_keypair(tmp_path / "keys")
    return load_signing_key(priv), load_verify_keys(tmp_path / "keys")


@pytest.fixture
def vehicle(gcs_key, tmp_path):
    return Vehicle(Verifier(gcs_key[1], fleet="demo"), StateStore(tmp_path / "state"))


def zone(key, zid: str, *, revision: int = 1, issued_at: float = 2000.0, kind: str = "nfz_add",
         target: int | str = "all", args: dict[str, Any] | None = None) -> bytes:
    args = {"id": zid, "polygon": SQUARE, **({"penalty": 0.01} if kind == "threat_add" else {})} if args is None else args
    return sign("command", {"revision": revision, "target_vehicle": target, "kind": kind, "args": args,
                            "issued_at": issued_at, "fleet": "demo", "mission_revision": None}, key)


def relayed(*commands: bytes, vehicle: int = 1, revision: int = 3) -> bytes:
    return wire.encode(wire.ConstraintSet(vehicle=vehicle, revision=revision, commands=commands))


def test_signed_zones_for_this_vehicle_and_mission_are_taken_once(vehicle, gcs_key):
    key = gcs_key[0]
    a, b = zone(key, "a", revision=1), zone(key, "b", revision=2, kind="threat_add", target=2)
    assert vehicle._merge_constraints(1, relayed(a, b)) == 2
    assert vehicle.zones == ["a", "b"] and vehicle.constraint_ids() == ["a", "b"]
    assert vehicle._merge_constraints(1, relayed(b, a)) == 0  # already held: nothing applied twice
    assert vehicle.zones == ["a", "b"]
    # persisted with the envelopes, so a restart can serve them on
    saved = vehicle.store.load_constraints(3)
    assert [bytes.fromhex(c["envelope"]) for c in saved] == [a, b]
    # and served back exactly as received
    served = wire.decode(vehicle._on_constraints_query("k", None))
    assert isinstance(served, wire.ConstraintSet) and served.commands == (a, b) and served.vehicle == 2


def test_what_a_peer_cannot_make_a_vehicle_take(vehicle, gcs_key, tmp_path, caplog):
    key = gcs_key[0]
    stranger = load_signing_key(generate_keypair(tmp_path / "stranger")[0])
    offer = sign("mission", {"revision": 9, "mission": {"name": "m"}, "issued_at": 3000.0, "fleet": "demo"}, key)
    cases = [
        zone(stranger, "forged"),  # not the GCS's key
        zone(key, "stale", issued_at=999.0),  # signed before the mission it is relayed for
        zone(key, "other-vehicle", target=4),  # addressed to another vehicle
        sign("command", {"revision": 5, "target_vehicle": "all", "kind": "rtl", "args": {}, "issued_at": 2000.0,
                      "fleet": "demo", "mission_revision": None}, key),
        offer,  # a mission is not a zone
        zone(key, "bad-shape", args={"id": "bad-shape", "polygon": [[0, 0], [1, 1]]}),
        b"\xc1 garbage",
    ]
    with caplog.at_level(logging.INFO):
        assert vehicle._merge_constraints(1, relayed(*cases)) == 0
    assert vehicle.zones == [] and vehicle.constraints_digest() == ""
    assert vehicle.counters["rejected_gcs"] == 6  # all but the stale one, which is only out of date
    assert {k: v for k, v in vehicle.counters.items() if k.startswith("rejected_") and k != "rejected_gcs"} == {
        "rejected_unknown_key": 1, "rejected_not_addressed": 1, "rejected_wrong_type": 2, "rejected_invalid": 1,
        "rejected_malformed": 1}  # by reason, summing to the total
    assert "constraints.stale peer=1 id=stale" in caplog.text


def test_a_zone_before_any_mission_is_refused_not_fatal(vehicle, gcs_key):
    vehicle.beliefs.mission = None
    cmd = wire.Command(revision=1, target_vehicle="all", kind="nfz_add", args={"id": "z", "polygon": SQUARE},
                       issued_at=0.0, fleet="demo", mission_revision=None)
    with pytest.raises(MissionError, match="no mission yet"):
        vehicle._take_constraint(cmd, zone(gcs_key[0], "z"), "d" * 64, source="gcs")
    assert vehicle.zone_commands.commands == () and vehicle.zones == []


def test_sets_for_another_revision_or_sender_are_ignored(vehicle, gcs_key):
    a = zone(gcs_key[0], "a")
    assert vehicle._merge_constraints(1, relayed(a, revision=2)) == 0  # the peer flies another revision
    assert vehicle._merge_constraints(3, relayed(a, vehicle=1)) == 0  # not the peer that was asked
    assert vehicle.counters["dropped_messages"] == 1
    assert vehicle._merge_constraints(1, b"not msgpack") == 0
    assert vehicle.counters["dropped_messages"] == 2
    vehicle.beliefs.mission = None
    assert vehicle._merge_constraints(1, relayed(a)) == 0 and vehicle.zones == []


def test_a_mission_preloaded_from_a_file_takes_zones_of_any_age(gcs_key, tmp_path):
    v = Vehicle(Verifier(gcs_key[1], fleet="demo"), StateStore(tmp_path / "s"), issued_at=None)
    assert v._merge_constraints(1, relayed(zone(gcs_key[0], "old", issued_at=1.0))) == 1


def test_the_digest_names_the_set_not_its_order(vehicle, gcs_key):
    a, b = zone(gcs_key[0], "a", revision=1), zone(gcs_key[0], "b", revision=2)
    other = Vehicle(vehicle.verifier, StateStore(vehicle.store.dir.parent / "other"))
    vehicle._merge_constraints(1, relayed(a, b))
    other._merge_constraints(1, relayed(b))
    assert other.constraints_digest() != vehicle.constraints_digest()
    other._merge_constraints(1, relayed(a))
    assert other.constraints_digest() == vehicle.constraints_digest()
    assert len(vehicle.constraints_digest()) == wire.DIGEST_HEX and constraint_digest([]) == ""
    wire.VehicleState(vehicle=1, t=0.0, position=(0.0, 0.0), alt=0.0, fuel=1.0, mode="AUTO", intention="idle",
                      committed=None, epoch=0, revision=3, constraints=vehicle.constraints_digest())


def test_a_truncated_envelope_is_dropped_not_fatal(vehicle, gcs_key):
    a = zone(gcs_key[0], "a")
    with pytest.raises(PeerProtocolError):
        vehicle.verifier.authentic(a[:-5])
    assert vehicle._merge_constraints(1, relayed(a[:-5], a)) == 1 and vehicle.zones == ["a"]


def removal(key, zid: str, *, revision: int, issued_at: float, kind: str = "nfz_remove") -> bytes:
    return sign("command", {"revision": revision, "target_vehicle": "all", "kind": kind, "args": {"id": zid},
                            "issued_at": issued_at, "fleet": "demo", "mission_revision": None}, key)


def test_a_removal_lifts_the_zone_and_the_latest_command_decides_in_any_order(vehicle, gcs_key):
    key = gcs_key[0]
    add = zone(key, "crane", revision=1, issued_at=2000.0)
    lift = removal(key, "crane", revision=2, issued_at=2001.0)
    again = zone(key, "crane", revision=3, issued_at=2002.0, args={"id": "crane", "polygon": [[0, 0], [5, 0], [5, 5]]})
    vehicle._merge_constraints(1, relayed(add))
    assert vehicle.zones == ["crane"] and vehicle.constraint_ids() == ["crane"]
    vehicle._merge_constraints(1, relayed(lift))
    assert vehicle.zones == [] and vehicle.constraint_ids() == []
    vehicle._merge_constraints(1, relayed(again))  # re-added with a new shape
    assert vehicle.zones == ["crane"] and vehicle.zone_commands.applied[("nfz", "crane")].args["polygon"][1] == [5, 0]
    # another vehicle hears the same three commands in the opposite order and ends with the same zones
    other = Vehicle(vehicle.verifier, StateStore(vehicle.store.dir.parent / "other"))
    for cmd in (again, lift, add):
        other._merge_constraints(1, relayed(cmd))
    assert other.zones == ["crane"] and other.constraints_digest() == vehicle.constraints_digest()
    assert other.zone_commands.applied[("nfz", "crane")].args == vehicle.zone_commands.applied[("nfz", "crane")].args


def test_latest_wins_ties_keep_the_zone_and_families_are_separate():
    def e(kind, zid, at, rev=1):
        return {"kind": kind, "args": {"id": zid, "polygon": SQUARE}, "issued_at": at, "revision": rev}

    assert list(active_zones([e("nfz_add", "a", 1.0), e("nfz_remove", "a", 2.0)])) == []
    assert list(active_zones([e("nfz_remove", "a", 2.0), e("nfz_add", "a", 1.0)])) == []
    assert list(active_zones([e("nfz_add", "a", 3.0), e("nfz_remove", "a", 2.0)])) == [("nfz", "a")]
    assert list(active_zones([e("nfz_remove", "a", 2.0), e("nfz_add", "a", 2.0)])) == [("nfz", "a")]  # tie: keep it
    # a threat and a no-fly zone may share an id: lifting one leaves the other
    assert list(active_zones([e("nfz_add", "a", 1.0), e("threat_add", "a", 1.0), e("threat_remove", "a", 2.0)])) \
        == [("nfz", "a")]


def test_template_zones_are_neither_shadowed_nor_lifted_in_flight(vehicle, gcs_key):
    key = gcs_key[0]
    assert vehicle._merge_constraints(1, relayed(removal(key, "block-a", revision=1, issued_at=2000.0))) == 0
    assert vehicle._merge_constraints(1, relayed(zone(key, "block-a"))) == 0
    assert vehicle.counters["rejected_gcs"] == 2 and vehicle.zone_commands.commands == ()
    with pytest.raises(MissionError, match="zone of the mission template"):
        vehicle._check_zone_command("nfz_remove", {"id": "block-a"})
    with pytest.raises(MissionError, match="id"):
        vehicle._check_zone_command("threat_remove", {"name": "x"})


def test_kept_commands_are_resumed_and_unreadable_ones_skipped(vehicle, gcs_key, caplog):
    key = gcs_key[0]
    vehicle._merge_constraints(1, relayed(zone(key, "a", revision=1), zone(key, "b", revision=2),
                                          removal(key, "a", revision=3, issued_at=2001.0)))
    saved = vehicle.store.load_constraints(3)
    restarted = Vehicle(vehicle.verifier, vehicle.store)
    with caplog.at_level(logging.ERROR):
        restarted._resume_constraints(saved + [{"kind": "selfdestruct", "args": {}}, {"kind": "nfz_add", "args": {"id": 3}}])
    assert restarted.zones == ["b"] and restarted.constraints_digest() == vehicle.constraints_digest()
    assert caplog.text.count("store.constraint_unreadable") == 2


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["nfz_add", "nfz_remove", "threat_add", "threat_remove"]),
                          st.sampled_from(["a", "b"]), st.integers(0, 5)), max_size=12), st.randoms())
def test_the_zones_in_force_do_not_depend_on_arrival_order(commands, rng):
    entries = [{"kind": k, "args": {"id": zid, "polygon": SQUARE}, "issued_at": float(at), "revision": i}
               for i, (k, zid, at) in enumerate(commands)]
    shuffled = list(entries)
    rng.shuffle(shuffled)
    mine, theirs = active_zones(entries), active_zones(shuffled)
    assert {k: e["revision"] for k, e in mine.items()} == {k: e["revision"] for k, e in theirs.items()}
    expected = {}
    for family, zid in {(x["kind"].split("_")[0], x["args"]["id"]) for x in entries}:
        latest = max((x for x in entries if x["kind"].startswith(family) and x["args"]["id"] == zid),
                     key=lambda x: (x["issued_at"], x["revision"], x["kind"].endswith("add")))
        if latest["kind"].endswith("_add"):
            expected[(family, zid)] = latest
    assert mine.keys() == expected.keys() and all(mine[k] is expected[k] for k in mine)
