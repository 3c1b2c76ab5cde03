"""Commands are bound to their fleet and, when asked, to a mission revision: real processes, real Zenoh.

One operator key is trusted by fleets "demo" and "alpha". A command the operator
signed for alpha, replayed on demo's keys by anyone, is refused and counted
(``verifier_wrong_fleet``); a command bound to a mission revision the vehicle does
not fly is refused and counted (``rejected_wrong_revision``) and does not burn its
revision: the same command, same revision, bound to the right mission revision is
taken next; and the real ``gcs`` CLI binds a command to the revision the fleet
flies without being told.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from agentd.security import generate_keypair, load_signing_key, sign
from agentd.transport.keys import Keys
from agentd.transport.zenoh_transport import ZenohTransport, make_config
from sitl.fleet import Fleet, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
ZONE = {"id": "z-alpha", "polygon": [[300, 430], [380, 430], [380, 470], [300, 470]]}


def status(fleet: Fleet) -> dict:  # type: ignore[type-arg]
    return asyncio.run(query_status(fleet, timeout=1.0)).get(1, {})


def replay_until(fleet: Fleet, payload: bytes, done: Callable[[dict], bool], timeout: float = 20.0) -> dict:  # type: ignore[type-arg]
    """Publish ``payload`` on demo's command key from a plain session until ``done(status)``; the last status."""

    async def go() -> dict:  # type: ignore[type-arg]
        t = await ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"], connect=[fleet.endpoint(1)]))
        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                await t.publish(Keys(fleet.fleet).cmd("all"), payload)
                await asyncio.sleep(0.5)
                replies = await asyncio.to_thread(status, fleet)
                if done(replies):
                    return replies
            return await asyncio.to_thread(status, fleet)
        finally:
            await t.close()

    return asyncio.run(go())


def counted(counter: str) -> Callable[[dict], bool]:  # type: ignore[type-arg]
    return lambda st: st.get("counters", {}).get(counter, 0) > 0


def test_commands_for_another_fleet_or_revision_are_refused_and_the_bound_one_is_taken(tmp_path: Path) -> None:
    priv, pub = generate_keypair(tmp_path / "keys", "gcs")
    key = load_signing_key(priv)
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1], speedup=5.0, trusted_keys=pub)
    fleet.start_sitl(1)
    fleet.start_agent(1)
    try:
        st = wait_until(lambda: (s := status(fleet)).get("mission") and s, 30)
        assert st and st["mission"] == "example", st
        now = time.time()
        body = {"revision": int(now * 1000), "target_vehicle": "all", "kind": "nfz_add", "args": ZONE,
                "issued_at": now, "mission_revision": None}
        st = replay_until(fleet, sign("command", dict(body, fleet="alpha"), key), counted("verifier_wrong_fleet"))
        assert st["counters"]["verifier_wrong_fleet"] >= 1, st["counters"]
        assert st["constraints"] == [] and st["counters"]["verifier_accepted"] == 0
        assert "reason=wrong_fleet" in fleet.log("agentd-1") and "'alpha'" in fleet.log("agentd-1")

        stale = dict(body, fleet="demo", revision=body["revision"] + 1, mission_revision=st["revision"] + 7)
        st = replay_until(fleet, sign("command", stale, key), counted("rejected_wrong_revision"))
        assert st["counters"]["rejected_wrong_revision"] >= 1 and st["constraints"] == [], st
        assert st["counters"]["verifier_accepted"] == 0 and st["counters"]["verifier_replay"] == 0, st["counters"]
        log = fleet.log("agentd-1")
        assert "command.rejected kind=nfz_add reason=wrong_revision" in log
        assert log.count("reason=wrong_revision") <= 5, "refusals must be logged rate-limited"

        # the operator's corrected resend, same command revision: the refused one did not burn it
        right = dict(stale, mission_revision=st["revision"])
        st = replay_until(fleet, sign("command", right, key), lambda s: s.get("constraints") == ["z-alpha"])
        assert st["constraints"] == ["z-alpha"] and st["counters"]["verifier_accepted"] == 1, st
        assert st["counters"]["verifier_replay"] == 0, st["counters"]

        # the gcs binds to the revision the fleet flies by itself
        r = subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, "--connect", fleet.endpoint(1),
                            "--timeout", "8", "nfz", "add", "--id", "z-demo", "--polygon", "300,430 380,430 380,470",
                            "--key", str(priv)], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
        assert f"for mission revision {st['revision']}" in r.stdout, r.stdout
        st = wait_until(lambda: (s := status(fleet)).get("constraints") == ["z-alpha", "z-demo"] and s, 20)
        assert st and st["counters"]["rejected_wrong_revision"] >= 1, st
        r = subprocess.run([sys.executable, "-m", "gcs.cli", "rtl", "--mission-revision", "-1", "--key", str(priv)],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "--mission-revision" in r.stderr and "Traceback" not in r.stderr
        assert fleet.agents[1].poll() is None and "transport.handler_error" not in fleet.log("agentd-1")
    finally:
        fleet.stop()
