"""A fleet on UTC, as docs/DEPLOY.md tells a real one to run: ``--clock-epoch 0``, so mission time is the UNIX time.

Real `sitl` and `agentd` processes of two vehicles at speedup 1 on that clock:
their states and proposals (times of about 1.8e9 s) pass the wire's bounds,
they negotiate and commit, and no loop or intention fails. (The fleet tests
otherwise start the clock when the fleet starts, so mission times stay small.)
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest

from sitl.fleet import Fleet, listen_states, query_status
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def test_a_fleet_on_utc_publishes_negotiates_and_commits(tmp_path: Path) -> None:
    with Fleet(mission=MISSION, workdir=tmp_path, vehicles=[1, 2], speedup=1.0, clock_epoch=0.0) as fleet:
        heard = asyncio.run(listen_states(fleet, 1, enough=lambda h: len(h) >= 3, timeout=30))
        assert len(heard) >= 3, heard
        assert all(abs(s.t - time.time()) < 60 for s in heard), [s.t for s in heard]  # mission time is UTC

        def both_committed() -> dict[int, dict] | None:
            st = asyncio.run(query_status(fleet, timeout=1.0))
            return st if set(st) == {1, 2} and all(s.get("committed") for s in st.values()) else None

        st = wait_until(both_committed, 60)
        assert st, asyncio.run(query_status(fleet, timeout=1.0))
        assert all(s["counters"]["epochs"] > 0 for s in st.values()), st
        for vid in (1, 2):
            log = fleet.log(f"agentd-{vid}")
            assert "loop_crashed" not in log and "intention.failed" not in log, log[-3000:]
            assert "commitment.start" in log
