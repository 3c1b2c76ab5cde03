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

from agentd import wire
from agentd.clock import FleetClock
from agentd.daemon.agent import Agent
from agentd.daemon.cli import timing_network
from agentd.daemon.config import DaemonConfig
from agentd.errors import MissionError
from agentd.model.mission import Mission
from agentd.model.template import load_mission, mission_to_dict
from agentd.security import (MAX_AGE_WALL_S, PeerKeys, ReplayGuard, SigningKey, Verifier, generate_keypair,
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
        agent, store = _agent(tmp_path, hub, mission, keys[1])
        reporting = asyncio.create_task(agent.autopilot.report())  # type: ignore[attr-defined]
        running = asyncio.create_task(agent.run())
        c = agent.counters
        try:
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
            assert [o.vehicle for o in store.load_observations()] == [2]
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
        finally:
            agent.stop()
            await asyncio.wait_for(running, 5.0)
            reporting.cancel()
            store.close()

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
        agent, store = _agent(tmp_path, hub, mission, keys[1])
        reporting = asyncio.create_task(agent.autopilot.report())  # type: ignore[attr-defined]
        running = asyncio.create_task(agent.run())
        forger = hub.transport("forger")

        def forged(vid: int, key: SigningKey | None) -> bytes:
            msg = wire.StatusReply(vehicle=vid, t=agent.clock.now(), status={"vehicle": vid, "mode": "FORGED"})
            return sign_peer(msg, key) if key is not None else wire.encode(msg)

        forger.queryable(k.status(1), lambda key, payload: forged(1, None))  # hides vehicle 1's counters
        forger.queryable(k.status(2), lambda key, payload: forged(2, keys[3]))  # vehicle 3 speaking for 2
        docs = []
        try:
            await until(lambda: agent.beliefs.mission is not None, 5.0, what="vehicle 1 flying its mission")
            for i, trusted in enumerate((path, EXAMPLE)):  # the keyed mission; the same without keys (identity off)
                out = io.StringIO()

                async def opener(config: object, i: int = i) -> object:
                    return hub.transport(f"gcs-{i}")

                argv = ["status", "--json", "--timeout", "2", "--mission", str(trusted)]
                assert await commands.run(argv, opener=opener, out=out) == 0  # type: ignore[arg-type]
                docs.append(json.loads(out.getvalue()))
        finally:
            agent.stop()
            await asyncio.wait_for(running, 5.0)
            reporting.cancel()
            store.close()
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
