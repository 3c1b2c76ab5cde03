"""A daemon whose planner is far too slow for its budget, in a real 2-vehicle fleet running the paper's DSA.

(The DSA plans with the micro planner at every round; the patrol negotiator does
not call it at epochs, so the DSA is what exercises the cut.)

The cut must happen on time (the negotiation rounds and the status queryable
keep their pace), the partial itineraries found before each cut are used (the
slowed vehicle still commits to targets and observes them), the cuts are
counted in its status, and its MAVLink link stays up (heartbeats flow both ways).
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import pytest

from sitl.fleet import Fleet, query_status

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def dsa_mission(tmp_path: Path) -> Path:
    """The example mission with the paper's DSA as its negotiator."""
    path = tmp_path / "example-dsa.yaml"
    path.write_text(MISSION.read_text() + "\nnegotiation: {kind: dsa}\n")
    return path


def test_slowed_planner_is_cut_and_the_vehicle_keeps_flying(tmp_path: Path) -> None:
    fleet = Fleet(mission=dsa_mission(tmp_path), workdir=tmp_path, vehicles=[1, 2], speedup=8.0,
                  agentd_args={1: ["--planner-slowdown", "0.02"]})
    with fleet:
        deadline = time.monotonic() + 90
        slow: dict = {}
        answer_s: list[float] = []
        while time.monotonic() < deadline:
            time.sleep(1.0)
            asked = time.monotonic()
            st = asyncio.run(query_status(fleet, timeout=1.0))
            answer_s.append(time.monotonic() - asked)
            slow = st.get(1, {})
            if slow and slow["counters"]["observations_published"] >= 2 and slow["counters"]["planner_cuts"] >= 3:
                break
        assert slow, fleet.log("agentd-1")[-3000:]
        c = slow["counters"]
        assert c["planner_cuts"] >= 3, c
        assert c["observations_published"] >= 2, "the partial itineraries were not flown"
        assert slow["link_ok"], "MAVLink heartbeats stopped while planning"
        assert "deadline_misses" in c and "cuts" in c
        timing = slow["timing"]
        assert timing["intentions"]["Planning"]["count"] >= 1
        # the queryable (on the same event loop as the planner's driver) answered promptly throughout
        assert max(answer_s) < 2.5, answer_s
