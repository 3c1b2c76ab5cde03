"""A plain Zenoh session with no credentials attacks a running fleet: real sitl/agentd processes, real Zenoh.

Without vehicle identity (``identity=False``: plain, unsigned links):
- a liveliness token for vehicle 9, which the mission does not have, must not
  make the fleet wait for a ghost (it used to halt every commitment);
- observations and states put on a vehicle's key but claiming the other, from
  vehicle 9, or timed far in the future or at +-1e300, are dropped and counted
  by reason, and none of them reaches the observation log (`gcs report` then
  runs on the state dirs as fast as ever);
- a daemon that knows its position before its first epoch publishes its state
  without its state loop crashing.

With identity on (the launcher's default: a key per vehicle in the mission):

- proposals, states and observations put on a vehicle's key, unsigned or
  signed with a key the mission does not list for that vehicle, and genuine
  ones recorded and re-put, are dropped and counted by reason (``unsigned``,
  ``wrong_key``, ``replayed``); a ghost liveliness token for a vehicle of the
  mission that never speaks makes no one wait: it is not present.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest

from agentd import wire
from agentd.security import generate_keypair, load_signing_key, sign_peer
from agentd.transport.keys import Keys
from agentd.transport.zenoh_transport import ZenohTransport, make_config
from gcs.logs import read_observations
from sitl.fleet import Fleet, listen_states, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def statuses(fleet: Fleet) -> dict[int, dict]:  # type: ignore[type-arg]
    return asyncio.run(query_status(fleet, timeout=1.0))


def state(vehicle: int, t: float) -> wire.VehicleState:
    return wire.VehicleState(vehicle=vehicle, t=t, position=(300.0, 300.0), alt=60.0, fuel=50.0, mode="AUTO",
                             intention="Planning", committed=None, epoch=1, revision=1, constraints="")


def raw(type_: str, body: dict, sender: int) -> bytes:  # type: ignore[type-arg]
    """An envelope the codec would never build (times past its bounds), as an attacker can."""
    return msgpack.packb({"v": 1, "type": type_, "from": sender, "body": body}, use_bin_type=True)


def test_ghost_tokens_and_spoofed_observations_and_states_are_ignored_and_the_fleet_flies(tmp_path: Path) -> None:
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1, 2], speedup=5.0, identity=False).start()  # plain links
    k = Keys(fleet.fleet)
    try:
        assert wait_until(lambda: len(statuses(fleet)) == 2, 30), "the fleet did not come up"

        async def attack() -> None:
            t = await ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"],
                                                      connect=[fleet.endpoint(1), fleet.endpoint(2)]))
            ghost = t.liveliness_token(k.alive(9))
            try:
                deadline = time.monotonic() + 25
                seq = 1000
                while time.monotonic() < deadline:
                    now = fleet.mission_time()
                    seq += 1
                    attacks = [
                        (k.obs(2), wire.encode(wire.Observation(vehicle=1, target="gate", t=now, seq=seq))),  # 1 on 2's key
                        (k.obs(9), wire.encode(wire.Observation(vehicle=9, target="gate", t=now, seq=seq))),  # a ghost
                        (k.obs(2), wire.encode(wire.Observation(vehicle=2, target="pier", t=now + 1e6, seq=seq))),
                        (k.obs(1), wire.encode(wire.Observation(vehicle=1, target="pier", t=now + 1e6, seq=seq))),
                        (k.obs(2), raw("observation", {"vehicle": 2, "target": "pier", "t": 1e300, "seq": seq}, 2)),
                        (k.obs(2), raw("observation", {"vehicle": 2, "target": "pier", "t": -1e300, "seq": seq}, 2)),
                        (k.state(2), wire.encode(state(1, now))),  # vehicle 1's state on 2's key
                        (k.state(2), wire.encode(state(2, now + 1e5))),
                        (k.state(1), wire.encode(state(1, now + 1e5))),
                        (k.state(9), wire.encode(state(9, now))),
                        (k.proposal(2), wire.encode(wire.Proposal(  # vehicle 1's proposal on 2's key
                            vehicle=1, epoch=int(now // 2), round=0, revision=1, committed=None,
                            itinerary=(wire.Visit(target="gate", eta=now + 20),), utility=1.0, sent_at=now))),
                        (k.proposal(9), wire.encode(wire.Proposal(  # a ghost's
                            vehicle=9, epoch=int(now // 2), round=0, revision=1, committed=None,
                            itinerary=(wire.Visit(target="gate", eta=now + 20),), utility=1.0, sent_at=now))),
                    ]
                    for key, payload in attacks:
                        await t.publish(key, payload)
                    await asyncio.sleep(0.25)
            finally:
                ghost.close()
                await t.close()

        asyncio.run(attack())
        st = statuses(fleet)
        assert set(st) == {1, 2}, st
        for vid, s in st.items():
            c = s["counters"]
            assert s["peers_alive"] == [3 - vid], s["peers_alive"]  # the ghost is no peer
            for reason in ("wrong_sender", "unknown_vehicle", "implausible_time", "bad_field"):
                assert c.get(f"dropped_{reason}", 0) > 0, (vid, reason, c)
            by_reason = sum(v for name, v in c.items() if name.startswith("dropped_") and name != "dropped_messages")
            assert by_reason == c["dropped_messages"], c
            assert c["loop_restarts"] == 0, c
        # the fleet kept negotiating and observing through the attack (a ghost used to stop every commitment)
        published = sum(s["counters"]["observations_published"] for s in st.values())
        assert published >= 2, {v: s["counters"] for v, s in st.items()}
        end = fleet.mission_time() + 60
        for vid in (1, 2):
            logged = read_observations(fleet.state_dir(vid)).observations
            assert logged and all(o.vehicle in (1, 2) and 0 <= o.t <= end for o in logged), logged
            log = fleet.log(f"agentd-{vid}")
            assert "suppressed=" in log and log.count("message.dropped") < 200, "drop warnings must be rate-limited"
        report = subprocess.run([sys.executable, "-m", "gcs.cli", "report", "--mission", str(MISSION),
                                 "--state-dir", str(fleet.state_dir(1)), "--state-dir", str(fleet.state_dir(2)),
                                 "--out", str(tmp_path / "report")], capture_output=True, text=True, timeout=120)
        assert report.returncode == 0, report.stdout + report.stderr
        assert all(p.poll() is None for p in fleet.agents.values())
    finally:
        fleet.stop()


def test_with_identity_forged_replayed_and_ghost_vehicles_change_nothing(tmp_path: Path) -> None:
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1, 2], speedup=5.0).start()  # 3 and 4 never fly
    k = Keys(fleet.fleet)
    intruder = load_signing_key(generate_keypair(tmp_path / "intruder", "intruder")[0])
    genuine = {load_signing_key(fleet.key_file(v)).id for v in (1, 2)}
    try:
        assert wait_until(lambda: len(statuses(fleet)) == 2, 30), "the fleet did not come up"
        assert wait_until(lambda: all(s["peers_alive"] == [3 - v] for v, s in statuses(fleet).items()), 20)
        recorded: dict[str, list[bytes]] = {"proposal": [], "state": [], "obs": []}

        async def attack() -> None:
            t = await ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"],
                                                      connect=[fleet.endpoint(1), fleet.endpoint(2)]))
            def record(leaf: str, payload: bytes) -> None:
                if wire.decode_envelope(payload).key in genuine:  # not our own forgeries, which we hear too
                    recorded[leaf].append(payload)

            subs = [t.subscribe(k.vehicle("*", leaf), lambda key, payload, leaf=leaf: record(leaf, payload))
                    for leaf in recorded]
            ghost = t.liveliness_token(k.alive(3))  # in the mission, never flies
            try:
                deadline = time.monotonic() + 25
                seq = 1000
                while time.monotonic() < deadline:
                    now = fleet.mission_time()
                    seq += 1
                    for vid in (1, 2):  # each daemon hears the fakes of the other
                        p = wire.Proposal(vehicle=vid, epoch=int(now // 2), round=0, revision=1, committed="gate",
                                          itinerary=(wire.Visit(target="gate", eta=now + 20),), utility=9.0, sent_at=now)
                        attacks = [
                            (k.proposal(vid), wire.encode(p)),
                            (k.state(vid), wire.encode(state(vid, now))),
                            (k.obs(vid), wire.encode(wire.Observation(vehicle=vid, target="gate", t=now, seq=seq))),
                            (k.proposal(vid), sign_peer(p, intruder)),
                            (k.state(vid), sign_peer(state(vid, now), intruder)),
                            (k.proposal(3), sign_peer(replace_vehicle(p, 3), intruder)),  # the ghost's words
                        ]
                        for key, payload in attacks:
                            await t.publish(key, payload)
                    for leaf, heard in recorded.items():  # the genuine messages heard a moment ago, played back
                        for payload in heard[-4:]:
                            await t.publish(k.vehicle(wire.decode(payload).vehicle, leaf), payload)  # type: ignore[attr-defined]
                    await asyncio.sleep(0.25)
            finally:
                ghost.close()
                for sub in subs:
                    sub.close()
                await t.close()

        before = {v: s["counters"]["observations_published"] for v, s in statuses(fleet).items()}
        asyncio.run(attack())
        assert all(recorded.values()), {leaf: len(h) for leaf, h in recorded.items()}
        st = statuses(fleet)
        assert set(st) == {1, 2}, st
        for vid, s in st.items():
            c = s["counters"]
            assert s["peers_alive"] == [3 - vid], s["peers_alive"]  # neither the ghost nor a forged vehicle 2
            for reason in ("unsigned", "wrong_key", "replayed"):
                assert c.get(f"dropped_{reason}", 0) > 0, (vid, reason, c)
            by_reason = sum(v for name, v in c.items() if name.startswith("dropped_") and name != "dropped_messages")
            assert by_reason == c["dropped_messages"], c
            assert c["loop_restarts"] == 0, c
            trace = s["epoch_trace"]
            peers = [row[trace["fields"].index("peers")] for row in trace["epochs"][-20:]]
            assert peers and max(peers) <= 1, peers  # nobody waited for the ghost
        # the fleet kept observing through the attack, and only what the vehicles did is logged
        assert sum(s["counters"]["observations_published"] - before[v] for v, s in st.items()) >= 2, st
        for vid in (1, 2):
            logged = read_observations(fleet.state_dir(vid)).observations
            assert logged and all(o.vehicle in (1, 2) and o.seq < 1000 for o in logged), logged
            log = fleet.log(f"agentd-{vid}")
            assert "suppressed=" in log and log.count("message.dropped") < 200, "drop warnings must be rate-limited"
        assert all(p.poll() is None for p in fleet.agents.values())
    finally:
        fleet.stop()


def replace_vehicle(p: wire.Proposal, vehicle: int) -> wire.Proposal:
    from dataclasses import replace

    return replace(p, vehicle=vehicle)


def test_a_daemon_with_a_position_before_its_first_epoch_publishes_its_state(tmp_path: Path) -> None:
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1], speedup=5.0)
    fleet.start_sitl(1)
    fleet.start_agent(1, with_mission=False)  # no mission: no epoch ever ticks, the position comes from telemetry
    try:
        heard = asyncio.run(listen_states(fleet, 1, enough=lambda h: len(h) >= 3, timeout=30))
        assert len(heard) >= 3 and all(s.revision is None and s.epoch == 0 for s in heard), heard
        st = statuses(fleet)[1]
        assert st["counters"]["loop_restarts"] == 0 and st["epoch"] == -1, st
        assert "epoch must be >= 0" not in fleet.log("agentd-1")
    finally:
        fleet.stop()
