"""A daemon started without a mission: operator commands that need one are refused, and it stays whole.

Real `sitl` + `agentd` processes on 127.0.0.1 and the real `gcs` CLI. A zone
added before the vehicle has any mission is not sent by the gcs (it binds
commands to the revision the fleet flies, and none does); sent unbound, it is
refused by the vehicle with a reason (zones belong to a mission revision); the daemon keeps perceiving, and the mission uploaded
next is taken and flown.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
from pathlib import Path

import pytest

from agentd.security import generate_keypair
from sitl.fleet import Fleet, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def test_a_zone_before_any_mission_is_refused_and_the_next_upload_flies(tmp_path: Path) -> None:
    generate_keypair(tmp_path / "keys", "gcs")
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1], speedup=5.0, trusted_keys=tmp_path / "keys" / "gcs.pub")
    fleet.start_sitl(1)
    fleet.start_agent(1, with_mission=False)
    try:
        def gcs(*args: str) -> subprocess.CompletedProcess[str]:
            return subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, "--connect",
                                   fleet.endpoint(1), "--timeout", "8", *args, "--key", str(tmp_path / "keys" / "gcs.key")],
                                  capture_output=True, text=True, timeout=60)

        zone = ("nfz", "add", "--id", "early", "--polygon", "300,430 380,430 380,470 300,470")
        r = gcs(*zone)  # bound to the fleet's current revision by default: there is none, so nothing is sent
        assert r.returncode == 1 and "said which mission revision it flies" in r.stderr, r.stdout + r.stderr
        r = gcs(*zone, "--mission-revision", "any")  # sent unbound: the vehicle itself refuses it
        assert r.returncode == 0, r.stdout + r.stderr
        wait_until(lambda: "no mission yet" in fleet.log("agentd-1"), 10, every=0.2)
        assert "command.rejected kind=nfz_add" in fleet.log("agentd-1") and "no mission yet" in fleet.log("agentd-1")
        r = gcs("upload", str(fleet.mission))  # the copy listing the vehicle keys: they go through the signed offer
        assert r.returncode == 0 and "vehicle 1: runs revision" in r.stdout, r.stdout + r.stderr
        st = wait_until(lambda: (s := asyncio.run(query_status(fleet, timeout=1.0)).get(1, {})).get("committed") and s, 30)
        st = st or asyncio.run(query_status(fleet, timeout=1.0)).get(1, {})
        assert st.get("mission") == "example" and st.get("committed"), st
        assert st["constraints"] == [] and st["counters"]["belief_revision_errors"] == 0
        assert fleet.agents[1].poll() is None
    finally:
        fleet.stop()
