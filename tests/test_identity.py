"""Per-vehicle identity on plain links: peer messages signed by the vehicle they name, checked against the mission.

Unit level: ``security.sign_peer`` / ``PeerKeys`` (who signed) and
``ReplayGuard`` (not older than the newest accepted). In process: one real
``Agent`` on the in-memory hub flying the example mission with a key per
vehicle; a "peer" on the hub speaks for vehicle 2 with vehicle 2's real key, an
attacker without it. Unsigned, wrongly signed, signed-by-another-vehicle and
replayed messages are dropped and counted by reason; a liveliness token alone
(a ghost, or a real vehicle gone silent) does not make a peer present; and
``gcs status`` shows the agent only as its signed status reply says, not as a
forger answering its status queryable does. The multi-process version:
tests/test_fleet_spoofing.py.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import json
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import msgpack
import pytest
import yaml
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey

from agentd import wire
from agentd.clock import FleetClock
from agentd.daemon.agent import Agent
from agentd.daemon.cli import timing_network
from agentd.daemon.config import DaemonConfig
from agentd.errors import MissionError
from agentd.model.mission import Mission
from agentd.model.template import load_mission, mission_to_dict
from agentd.security import (MAX_AGE_WALL_S, LinkKeys, PeerKeys, ReplayGuard, SigningKey, Verifier, generate_keypair,
                             load_signing_key, public_raw, sign_peer)
from agentd.store import StateStore
from agentd.testing import MemoryHub, until
from agentd.transport.keys import Keys
from gcs import commands
from tests.test_agent_inprocess import FakeAutopilot

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "missions" / "example.yaml"
SPEEDUP = 4.0


def vehicle_keys(tmp_path: Path, ids: tuple[int, ...] = (1, 2, 3, 4)) -> dict[int, SigningKey]:
    return {v: load_signing_key(generate_keypair(tmp_path / "ids", f"vehicle-{v}")[0]) for v in ids}


def keyed(mission: Mission, keys: dict[int, SigningKey]) -> Mission:
    return replace(mission, vehicles=tuple(replace(v, key=public_raw(keys[v.id].public)) for v in mission.vehicles))


def state(vehicle: int, t: float, **kw: object) -> wire.VehicleState:
    fields = dict(vehicle=vehicle, t=t, position=(60.0, 30.0), alt=65.0, fuel=90.0, mode="AUTO.LOITER",
                  intention="Planning", committed=None, epoch=1, revision=1, constraints="")
    fields.update(kw)
    return wire.VehicleState(**fields)  # type: ignore[arg-type]


def proposal(vehicle: int, now: float, epoch_s: float = 2.0, **kw: object) -> wire.Proposal:
    fields = dict(vehicle=vehicle, epoch=int(now // epoch_s), round=1, revision=1, committed=None,
                  itinerary=(wire.Visit(target="pier", eta=now + 30),), utility=1.0, sent_at=now)
    fields.update(kw)
    return wire.Proposal(**fields)  # type: ignore[arg-type]


# --- unit: who signed, and the replay rule ----------------------------------------------------------------------


def test_peer_keys_tell_the_vehicle_that_signed_from_everyone_else(tmp_path: Path) -> None:
    keys = vehicle_keys(tmp_path, (1, 2, 3))
    mine = PeerKeys({v: public_raw(k.public) for v, k in keys.items()})
    msg = state(2, 10.0)
    mine.verify(wire.decode_envelope(sign_peer(msg, keys[2])))  # vehicle 2's own: holds

    def reason(payload: bytes) -> str:
        with pytest.raises(wire.MessageRejected) as info:
            mine.verify(wire.decode_envelope(payload))
        return info.value.reason

    assert reason(wire.encode(msg)) == "unsigned"
    assert reason(sign_peer(msg, keys[3])) == "wrong_key"  # vehicle 3 speaking for vehicle 2
    stranger = load_signing_key(generate_keypair(tmp_path / "x", "stranger")[0])
    assert reason(sign_peer(msg, stranger)) == "wrong_key"
    env = msgpack.unpackb(sign_peer(msg, keys[2]))
    env["body"]["position"] = [500.0, 500.0]  # moved after signing
    assert reason(msgpack.packb(env, use_bin_type=True)) == "bad_signature"
    env = msgpack.unpackb(sign_peer(msg, keys[2]))
    env["sig"] = bytes(64)
    assert reason(msgpack.packb(env, use_bin_type=True)) == "bad_signature"
    # any reader still decodes a signed vehicle message (gcs status, feeds); GCS types still need the verifier
    assert wire.decode(sign_peer(msg, keys[2])) == msg
    with pytest.raises(ValueError):
        sign_peer(wire.StatusQuery(), keys[2])  # type: ignore[arg-type]


def test_link_keys_give_each_pair_one_key_and_a_tag_only_that_pair_can_make() -> None:
    one, two, three = LinkKeys(1, "demo"), LinkKeys(2, "demo"), LinkKeys(3, "demo")
    assert one.check(2, b"x", {1: bytes(16)}) is None  # no pair key yet: nothing to check
    assert one.learn(2, two.public) and two.learn(1, one.public) and three.learn(1, one.public)
    assert not one.learn(2, two.public)  # the same key again: nothing new
    one.learn(3, three.public)
    data = wire.tag_bytes("proposal", wire.to_body(proposal(2, 10.0)))
    tags = two.tags(data)
    assert set(tags) == {1} and one.check(2, data, tags) is True
    assert one.check(2, data + b"!", tags) is False  # another body
    assert one.check(3, data, tags) is False  # vehicle 3 holds its own pair key with 1, not 2's
    assert one.check(2, data, three.tags(data)) is False  # ... so it cannot make 2's tag
    # the tag names its direction: 1's tag for 2 on the same bytes is not 2's tag for 1
    assert one.tags(data)[2] != tags[1] and two.check(1, data, {2: tags[1]}) is False
    assert one.check(2, data, None) is None and one.check(2, data, {5: tags[1]}) is None
    # a restarted vehicle 2 draws a new key: its tags fail until we learn it (the signature still holds meanwhile)
    two_again = LinkKeys(2, "demo")
    two_again.learn(1, one.public)
    assert one.check(2, data, two_again.tags(data)) is False
    assert one.learn(2, two_again.public) and one.check(2, data, two_again.tags(data)) is True
    # the same two key pairs in another fleet derive another pair key
    x1, x2 = X25519PrivateKey.generate(), X25519PrivateKey.generate()
    a, b = LinkKeys(1, "demo", x1), LinkKeys(2, "demo", x2)
    a.learn(2, b.public)
    b_other = LinkKeys(2, "other", x2)
    b_other.learn(1, a.public)
    assert b_other.public == b.public and a.check(2, data, b_other.tags(data)) is False
    with pytest.raises(ValueError):
        one.learn(4, bytes(32))  # a low-order point: no shared secret
    with pytest.raises(ValueError):
        one.learn(4, b"short")
    assert one.peers() == [2, 3]  # the bad keys left nothing behind


def test_a_tagged_message_still_carries_the_signature_every_other_reader_checks(tmp_path: Path) -> None:
    keys = vehicle_keys(tmp_path, (1, 2))
    mine = PeerKeys({v: public_raw(k.public) for v, k in keys.items()})
    one, two = LinkKeys(1, "demo"), LinkKeys(2, "demo")
    one.learn(2, two.public)
    two.learn(1, one.public)
    msg = state(2, 10.0, kx=two.public)
    payload = sign_peer(msg, keys[2], two)
    env = wire.decode_envelope(payload)
    mine.verify(env)  # the GCS and a peer without the pair key check the signature as before
    assert wire.decode(payload) == msg and env.tags is not None and set(env.tags) == {1}
    assert one.check(2, env.tagged_bytes, env.tags) is True  # type: ignore[arg-type]
    raw = msgpack.unpackb(payload)
    raw["body"]["fuel"] = 1.0  # altered after tagging: neither the tag nor the signature holds
    altered = wire.decode_envelope(msgpack.packb(raw, use_bin_type=True))
    assert one.check(2, altered.tagged_bytes, altered.tags) is False  # type: ignore[arg-type]
    with pytest.raises(wire.MessageRejected):
        mine.verify(altered)


def test_the_replay_guard_takes_only_newer_messages_per_sender_and_type() -> None:
    g = ReplayGuard()
    g.check(proposal(2, 100.0, round=1), 100.5, 1.0)
    g.check(proposal(2, 100.0, round=2), 100.5, 1.0)  # the next round at the same clock reading: newer
    g.check(proposal(3, 90.0), 100.5, 1.0)  # another sender has its own
    g.check(state(2, 99.0), 100.5, 1.0)  # another type too
    for old in (proposal(2, 100.0, round=2), proposal(2, 100.0, round=1), proposal(2, 99.0, round=3)):
        with pytest.raises(wire.MessageRejected, match="not newer") as info:
            g.check(old, 101.0, 1.0)
        assert info.value.reason == "replayed"
    g.check(proposal(2, 101.0), 101.0, 1.0)
    with pytest.raises(wire.MessageRejected, match="old") as info:  # a recording from before a restart
        ReplayGuard().check(state(2, 10.0), 10.0 + 4 * (MAX_AGE_WALL_S + 1), 4.0)
    assert info.value.reason == "replayed"
    ReplayGuard().check(state(2, 10.0), 10.0 + 4 * (MAX_AGE_WALL_S - 1), 4.0)  # the age bound is wall time


# --- in process: one real agent, its keyed mission, a genuine peer and an attacker ----------------------------------


def _agent(tmp_path: Path, hub: MemoryHub, mission: Mission, key: SigningKey | None) -> tuple[Agent, StateStore]:
    cfg = DaemonConfig(vehicle_id=1, fleet="demo", mission=mission, mission_path=EXAMPLE, state_dir=tmp_path / "state",
                       speedup=SPEEDUP, clock_epoch=time.time(), deadline_s=2.0, planning_s=0.4, seed=7,
                       state_period_s=0.2)
    store = StateStore(cfg.state_dir)
    agent = Agent(cfg, transport=hub.transport(1), autopilot=FakeAutopilot(), store=store,  # type: ignore[arg-type]
                  clock=FleetClock(epoch=cfg.clock_epoch, speedup=cfg.speedup), network=timing_network(cfg),
                  verifier=Verifier([], fleet="demo"), vehicle_key=key)
    return agent, store


@contextlib.asynccontextmanager
async def _flying(tmp_path: Path, hub: MemoryHub, mission: Mission,  # type: ignore[no-untyped-def]
                  key: SigningKey | None):
    """``_agent`` running with its fake autopilot reporting; stopped, and its store closed, on the way out."""
    agent, store = _agent(tmp_path, hub, mission, key)
    reporting = asyncio.create_task(agent.autopilot.report())  # type: ignore[attr-defined]
    running = asyncio.create_task(agent.run())  # starts at the first await inside the block
    try:
        yield agent, store
    finally:
        agent.stop()
        await asyncio.wait_for(running, 5.0)
        reporting.cancel()
        store.close()


def test_only_what_a_vehicle_signed_counts_and_a_token_alone_is_no_presence(tmp_path: Path) -> None:
    keys = vehicle_keys(tmp_path)
    mission = keyed(load_mission(EXAMPLE), keys)
    k = Keys("demo")

    async def go() -> None:
        hub = MemoryHub()
        peer, attacker = hub.transport(2), hub.transport("attacker")
        heard: list[bytes] = []
        attacker.subscribe(k.proposal(1), lambda key, payload: heard.append(payload))
        attacker.subscribe(k.state(1), lambda key, payload: heard.append(payload))
        async with _flying(tmp_path, hub, mission, keys[1]) as (agent, store):
            c = agent.counters
            await until(lambda: len(heard) >= 3, 5.0, what="vehicle 1 publishing")
            ours = PeerKeys(mission.vehicle_keys())
            for payload in heard:  # what it publishes carries its own signature
                ours.verify(wire.decode_envelope(payload))
            token2, ghost3 = peer.liveliness_token(k.alive(2)), attacker.liveliness_token(k.alive(3))
            await asyncio.sleep(0.3)
            now = agent.clock.now()
            assert agent.beliefs.peers[2].alive and agent.beliefs.peers[3].alive  # both tokens are seen...
            assert agent.status()["peers_alive"] == []  # ...but neither vehicle has said anything verified

            # the attacker speaks for vehicle 2 without its key: nothing of it is believed
            forged = [(k.state(2), wire.encode(state(2, now))),
                      (k.proposal(2), wire.encode(proposal(2, now))),
                      (k.obs(2), wire.encode(wire.Observation(vehicle=2, target="gate", t=now, seq=7))),
                      (k.state(2), sign_peer(state(2, now), keys[3]))]  # vehicle 3's key, vehicle 2's name
            for key_, payload in forged:
                await attacker.publish(key_, payload)
            await until(lambda: c.get("dropped_unsigned", 0) == 3 and c.get("dropped_wrong_key", 0) == 1, 2.0,
                        what="the forgeries counted")
            tampered = msgpack.unpackb(sign_peer(state(2, now), keys[2]))
            tampered["body"]["fuel"] = 1.0
            await attacker.publish(k.state(2), msgpack.packb(tampered, use_bin_type=True))
            await until(lambda: c.get("dropped_bad_signature", 0) == 1, 2.0, what="the tampered state counted")
            assert 2 not in agent.beliefs.peers or agent.beliefs.peers[2].state is None
            assert agent.status()["peers_alive"] == [] and agent.store.load_observations() == []

            # vehicle 2 itself: believed, present, and its messages cannot be played back
            genuine = {"state": sign_peer(state(2, agent.clock.now()), keys[2]),
                       "proposal": sign_peer(proposal(2, agent.clock.now()), keys[2]),
                       "obs": sign_peer(wire.Observation(vehicle=2, target="gate", t=agent.clock.now(), seq=1), keys[2])}
            for leaf, payload in genuine.items():
                await peer.publish(k.vehicle(2, leaf), payload)
            await until(lambda: agent.status()["peers_alive"] == [2], 2.0, what="vehicle 2 present")
            assert agent.beliefs.peers[2].state is not None and agent.inbox.latest[2].vehicle == 2
            # the store's writer thread logs it (never on the loop): on a loaded machine it may land a moment later
            await until(lambda: [o.vehicle for o in store.load_observations()] == [2], 2.0, what="2's observation logged")
            dropped = c["dropped_messages"]
            for leaf, payload in genuine.items():  # the attacker re-puts every genuine message
                await attacker.publish(k.vehicle(2, leaf), payload)
            await until(lambda: c.get("dropped_replayed", 0) == 3, 2.0, what="the replays counted")
            assert c["dropped_messages"] == dropped + 3 and [o.vehicle for o in store.load_observations()] == [2]
            by_reason = sum(v for name, v in c.items() if name.startswith("dropped_") and name != "dropped_messages")
            assert by_reason == c["dropped_messages"], c

            # vehicle 2 goes silent with its token still up (or a ghost holds it): gone after a few epochs
            presence = agent.beliefs.presence_s
            assert presence is not None and presence >= 4 * mission.epoch_s
            await until(lambda: agent.status()["peers_alive"] == [], 2 * presence / SPEEDUP, what="vehicle 2 gone")
            assert agent.beliefs.peers[2].alive  # the token never went
            assert 2 not in agent.patrolling_peers() and 3 not in agent.patrolling_peers()
            epochs = agent.driver.counters["epochs"]
            await until(lambda: agent.driver.counters["epochs"] >= epochs + 2, 3.0, what="epochs negotiated")
            assert agent.driver.trace.snapshot(last=1)["epochs"][0][1] == 0  # waited for no peer
            token2.close()
            ghost3.close()
            assert c["loop_restarts"] == 0

    asyncio.run(asyncio.wait_for(go(), 40.0))


def test_a_peer_holding_our_pair_key_is_checked_by_its_tag_and_nothing_else_gets_past(tmp_path: Path) -> None:
    """Vehicle 2 announces its link key in a signed state; vehicle 1 (the agent) announces its own. From then on
    2's messages are taken on their tag (no signature check); a tag made without the pair key, a tagged message
    altered in flight and a replay are each refused, and a tag alone never stands in for a missing key."""
    keys = vehicle_keys(tmp_path)
    mission = keyed(load_mission(EXAMPLE), keys)
    k = Keys("demo")
    two, stranger = LinkKeys(2, "demo"), LinkKeys(2, "demo")  # the stranger claims to be 2 with a key of its own

    async def go() -> None:
        hub = MemoryHub()
        peer, attacker = hub.transport(2), hub.transport("attacker")
        ours: list[wire.Envelope] = []
        peer.subscribe(k.state(1), lambda key, payload: ours.append(wire.decode_envelope(payload)))
        async with _flying(tmp_path, hub, mission, keys[1]) as (agent, store):
            c = agent.counters
            await until(lambda: bool(ours), 5.0, what="vehicle 1's first state")
            kx1 = ours[-1].message.kx  # type: ignore[union-attr]
            assert kx1 is not None and ours[-1].tags is None  # it knows no pair key yet: signed only
            assert two.learn(1, kx1) and stranger.learn(1, kx1)
            await peer.publish(k.state(2), sign_peer(state(2, agent.clock.now(), kx=two.public), keys[2]))
            await until(lambda: agent.link_keys.peers() == [2], 2.0, what="vehicle 2's link key learnt")  # type: ignore[union-attr]
            await until(lambda: ours[-1].tags is not None, 2.0, what="vehicle 1 tagging for 2")
            tagged = ours[-1]
            assert set(tagged.tags) == {2} and two.check(1, tagged.tagged_bytes, tagged.tags) is True  # type: ignore[arg-type]

            sigs = c.get("peer_signatures_checked", 0)
            genuine = sign_peer(proposal(2, agent.clock.now()), keys[2], two)
            await peer.publish(k.proposal(2), genuine)
            await until(lambda: c.get("peer_tags_checked", 0) == 1, 2.0, what="2's proposal taken on its tag")
            assert agent.inbox.latest[2].vehicle == 2 and c.get("peer_signatures_checked", 0) == sigs

            # the stranger's tag is made with a pair key of its own: refused, whether or not it signs
            body = wire.to_body(proposal(2, agent.clock.now()))
            tags = stranger.tags(wire.tag_bytes("proposal", body))
            await attacker.publish(k.proposal(2), wire.envelope_bytes("proposal", body, 2, tags=tags))
            await attacker.publish(k.proposal(2), sign_peer(proposal(2, agent.clock.now()), keys[3], stranger))
            await until(lambda: c.get("dropped_unsigned", 0) == 1 and c.get("dropped_wrong_key", 0) == 1, 2.0,
                        what="the stranger's tags refused")
            raw = msgpack.unpackb(sign_peer(proposal(2, agent.clock.now()), keys[2], two))
            raw["body"]["utility"] = 99.0  # altered in flight: the tag fails, and so does the signature
            await attacker.publish(k.proposal(2), msgpack.packb(raw, use_bin_type=True))
            await attacker.publish(k.proposal(2), genuine)  # played back: its tag holds, the replay guard does not
            await until(lambda: c.get("dropped_bad_signature", 0) == 1 and c.get("dropped_replayed", 0) == 1, 2.0,
                        what="the altered and the replayed proposal refused")
            assert agent.inbox.latest[2].itinerary.utility == 1.0 and c.get("peer_tags_checked", 0) == 2
            assert c["loop_restarts"] == 0

    asyncio.run(asyncio.wait_for(go(), 40.0))


def test_without_its_listed_key_a_daemon_refuses_the_mission(tmp_path: Path) -> None:
    keys = vehicle_keys(tmp_path)
    mission = keyed(load_mission(EXAMPLE), keys)

    async def accept(key: SigningKey | None) -> None:
        agent, store = _agent(tmp_path / str(id(key)), MemoryHub(), mission, key)
        try:
            agent._accept(1, mission)
        finally:
            store.close()

    with pytest.raises(MissionError, match="no key of its own"):
        asyncio.run(accept(None))
    with pytest.raises(MissionError, match=f"lists key .* for vehicle 1, but this daemon's --vehicle-key is {keys[2].id}"):
        asyncio.run(accept(keys[2]))
    asyncio.run(accept(keys[1]))

    # the command line says so and exits 2 before it opens anything (no traceback)
    path = tmp_path / "keyed.yaml"
    path.write_text(yaml.safe_dump(mission_to_dict(mission)))
    common = [sys.executable, "-m", "agentd.cli", "--id", "1", "--mission", str(path), "--state-dir", str(tmp_path / "cli")]
    r = subprocess.run(common, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no key of its own" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = subprocess.run([*common, "--vehicle-key", str(tmp_path / "ids" / "vehicle-3.key")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert f"{path}: vehicles: the mission lists key" in r.stderr and keys[3].id in r.stderr, r.stderr


def test_a_mission_over_the_network_listing_another_key_for_us_is_refused(tmp_path: Path) -> None:
    from agentd.security import sign

    keys = vehicle_keys(tmp_path)
    gcs = load_signing_key(generate_keypair(tmp_path / "gcs")[0])
    other = vehicle_keys(tmp_path / "other", (1,))
    rekeyed = keyed(load_mission(EXAMPLE), {**keys, 1: other[1]})

    async def go() -> None:
        agent, store = _agent(tmp_path, MemoryHub(), load_mission(EXAMPLE), keys[1])
        agent.verifier = Verifier([gcs.public], fleet="demo")
        agent._accept(1, agent.config.mission)  # type: ignore[arg-type]
        offer = sign("mission", {"revision": 5, "mission": mission_to_dict(replace(rekeyed, revision=5)),
                                 "issued_at": 1.0, "fleet": "demo"}, gcs)
        agent._on_mission("uav/demo/gcs/mission", offer)
        assert agent.counters.get("rejected_invalid") == 1 and agent.queue.empty()
        assert agent.verifier.last_revision(gcs.id, "mission") is None  # refused: its revision not burnt
        good = sign("mission", {"revision": 5, "mission": mission_to_dict(replace(keyed(rekeyed, keys), revision=5)),
                                "issued_at": 1.0, "fleet": "demo"}, gcs)
        agent._on_mission("uav/demo/gcs/mission", good)
        assert agent.queue.qsize() == 1 and agent.verifier.last_revision(gcs.id, "mission") == 5
        store.close()

    asyncio.run(go())


def test_a_constraint_set_must_be_signed_by_the_vehicle_that_serves_it(tmp_path: Path) -> None:
    keys = vehicle_keys(tmp_path)
    mission = keyed(load_mission(EXAMPLE), keys)

    async def go() -> None:
        agent, store = _agent(tmp_path, MemoryHub(), mission, keys[1])
        agent._accept(1, mission)
        held = wire.ConstraintSet(vehicle=2, revision=1, commands=())
        assert agent._merge_constraints(2, wire.encode(held)) == 0
        assert agent._merge_constraints(2, sign_peer(held, keys[3])) == 0
        assert agent.counters.get("dropped_unsigned") == 1 and agent.counters.get("dropped_wrong_key") == 1
        assert agent._merge_constraints(2, sign_peer(held, keys[2])) == 0 and agent.counters["dropped_messages"] == 2
        served = wire.decode_envelope(agent._on_constraints_query("uav/demo/v/1/constraints", None))  # type: ignore[arg-type]
        PeerKeys(mission.vehicle_keys()).verify(served)  # what it serves carries its own signature
        store.close()

    asyncio.run(go())


def test_gcs_status_shows_a_daemon_only_as_its_signed_reply_says(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    keys = vehicle_keys(tmp_path)
    mission = keyed(load_mission(EXAMPLE), keys)
    path = tmp_path / "keyed.yaml"
    path.write_text(yaml.safe_dump(mission_to_dict(mission)))
    k = Keys("demo")

    async def go() -> tuple[list[dict], list[dict]]:  # type: ignore[type-arg]
        hub = MemoryHub()
        async with _flying(tmp_path, hub, mission, keys[1]) as (agent, store):
            forger = hub.transport("forger")

            def forged(vid: int, key: SigningKey | None) -> bytes:
                msg = wire.StatusReply(vehicle=vid, t=agent.clock.now(), status={"vehicle": vid, "mode": "FORGED"})
                return sign_peer(msg, key) if key is not None else wire.encode(msg)

            forger.queryable(k.status(1), lambda key, payload: forged(1, None))  # hides vehicle 1's counters
            forger.queryable(k.status(2), lambda key, payload: forged(2, keys[3]))  # vehicle 3 speaking for 2
            docs = []
            await until(lambda: agent.beliefs.mission is not None, 5.0, what="vehicle 1 flying its mission")
            for i, trusted in enumerate((path, EXAMPLE)):  # the keyed mission; the same without keys (identity off)
                out = io.StringIO()

                async def opener(config: object, i: int = i) -> object:
                    return hub.transport(f"gcs-{i}")

                argv = ["status", "--json", "--timeout", "2", "--mission", str(trusted)]
                assert await commands.run(argv, opener=opener, out=out) == 0  # type: ignore[arg-type]
                docs.append(json.loads(out.getvalue()))
        return docs[0], docs[1]

    keyed_doc, plain_doc = asyncio.run(asyncio.wait_for(go(), 40.0))
    err = capsys.readouterr().err
    (one,) = keyed_doc
    assert one["vehicle"] == 1 and one["mode"] != "FORGED" and "deadline_misses" in one["counters"], one
    assert "uav/demo/v/1/status: reply dropped (unsigned: status_reply of vehicle 1 carries no signature" in err
    assert "uav/demo/v/2/status: reply dropped (wrong_key: status_reply of vehicle 2 is signed with vehicle 3's " \
           "key" in err
    assert sorted(d["vehicle"] for d in plain_doc) == [1, 2]  # identity off: every well-formed reply, as before
    assert "unverified" not in err
