"""A companion computer without SPIN or a C compiler: agentd boots on the exact analysis and flies.

Real `sitl` and `agentd` processes whose PATH holds neither `spin` nor `gcc`
(the test checks they cannot be found there); the daemon takes the largest safe
Planning budget from agentd.timing.exact, takes the mission, publishes its state
and commits to a target. `agentd verify`, the SPIN verifier, says clearly that
it needs SPIN there.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sitl.fleet import Fleet, listen_states, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def test_agentd_boots_and_flies_with_spin_and_gcc_hidden(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    assert shutil.which("spin") is None and shutil.which("gcc") is None
    fleet = Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1], speedup=5.0)
    fleet.start_sitl(1)
    fleet.start_agent(1)
    try:
        heard = asyncio.run(listen_states(fleet, 1, enough=lambda h: any(s.revision is not None for s in h),
                                          timeout=40))
        assert any(s.revision == 1 for s in heard), heard[-3:]
        st = wait_until(lambda: (s := asyncio.run(query_status(fleet, timeout=1.0)).get(1, {})).get("committed") and s, 40)
        assert st and st["mission"] == "example" and st["committed"], st
        log = fleet.log("agentd-1")
        assert "timing.planning_budget source=analysis budget_s=" in log, log[-2000:]
        assert fleet.agents[1].poll() is None
        r = subprocess.run([sys.executable, "-m", "agentd.cli", "verify", "--planning", "2"], capture_output=True,
                           text=True, timeout=60, env=dict(os.environ))
        assert r.returncode != 0 and "SPIN" in r.stderr and "Traceback" not in r.stderr, r.stderr
    finally:
        fleet.stop()
