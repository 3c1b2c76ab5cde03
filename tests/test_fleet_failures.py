"""Failures a fleet must survive, with real processes: low fuel, a GCS recall, a vehicle lost.

One 3-vehicle fleet flies a copy of the example mission whose vehicles burn
fuel fast. Vehicle 1 runs out of useful fuel and must fly home and release its
targets by itself; vehicle 2 is recalled by a signed `gcs rtl`; vehicle 3's
daemon is killed outright; and the survivors keep visiting targets throughout.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from agentd.security import generate_keypair
from sitl.fleet import Fleet, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

EXAMPLE = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def status(fleet: Fleet) -> dict[int, dict]:
    return asyncio.run(query_status(fleet, timeout=1.0))


def test_low_fuel_recall_and_a_lost_vehicle(tmp_path: Path) -> None:
    doc = yaml.safe_load(EXAMPLE.read_text())
    doc["fuel"] = {"capacity": 100.0, "burn_per_m": 0.0, "f_min": 10.0}
    mission = tmp_path / "mission.yaml"
    mission.write_text(yaml.safe_dump(doc))
    thirsty = dict(doc, fuel={"capacity": 100.0, "burn_per_m": 0.04, "f_min": 10.0})  # about 2 km of range
    thirsty_path = tmp_path / "thirsty.yaml"
    thirsty_path.write_text(yaml.safe_dump(thirsty))
    generate_keypair(tmp_path / "keys", "gcs")
    fleet = Fleet(mission=mission, workdir=tmp_path, vehicles=[1, 2, 3, 4], speedup=8.0,
                  trusted_keys=tmp_path / "keys" / "gcs.pub")
    with fleet:
        # vehicle 1 (daemon and sitl) burns 0.04 per metre; restart both with that mission
        fleet._terminate(fleet.agents.pop(1))
        fleet._terminate(fleet.sitl.pop(1))
        fleet.mission = fleet.with_keys(thirsty_path)
        fleet.start_sitl(1)
        fleet.start_agent(1)
        fleet.mission = mission

        low = wait_until(lambda: (status(fleet).get(1) or {}).get("low_fuel"), 90)
        assert low, fleet.log("agentd-1")[-3000:]
        # home along the path around the zones (a mission), then the autopilot's RTL above home
        st1 = wait_until(lambda: (lambda s: s if s and s["mode"] in ("AUTO.RTL", "AUTO.LAND") else None)(status(fleet).get(1)), 30)
        assert st1 and st1["home_bound"], status(fleet).get(1)
        assert st1["committed"] is None, "a vehicle going home keeps no target"
        assert "vehicle.returning_home reason=low fuel" in fleet.log("agentd-1")

        connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
        r = subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, *connect, "rtl", "--vehicle", "2",
                            "--key", str(tmp_path / "keys" / "gcs.key")], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        st2 = wait_until(lambda: (lambda s: s if s and s["recalled"] and s["mode"] == "AUTO.RTL" else None)(status(fleet).get(2)), 30)
        assert st2 and st2["committed"] is None

        before = status(fleet)[4]["counters"]["observations_published"]
        fleet.stop_agent(3, kill=True)
        gone = wait_until(lambda: (lambda s: s if s and 3 not in s["peers_alive"] else None)(status(fleet).get(4)), 10)
        assert gone, "vehicle 4 still believes vehicle 3 alive"
        # vehicle 4 now flies alone: it keeps observing and takes the targets the others released
        seen_4: set[str] = set()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(seen_4) < 3:
            c = status(fleet)[4]["committed"]
            if c:
                seen_4.add(c)
            time.sleep(0.5)
        assert len(seen_4) >= 3, seen_4
        assert status(fleet)[4]["counters"]["observations_published"] > before
        assert all(proc.poll() is None for proc in fleet.sitl.values())
