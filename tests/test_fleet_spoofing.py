"""A plain Zenoh session with no credentials attacks a running fleet: real sitl/agentd processes, real Zenoh.

- a liveliness token for vehicle 9, which the mission does not have, must not
  make the fleet wait for a ghost (it used to halt every commitment);
- observations and states put on a vehicle's key but claiming the other, from
  vehicle 9, or timed far in the future or at +-1e300, are dropped and counted
  by reason, and none of them reaches the observation log (`gcs report` then
  runs on the state dirs as fast as ever);
- a daemon that knows its position before its first epoch publishes its state
  without its state loop crashing.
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
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1, 2], speedup=5.0).start()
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
