"""Multi-process fleet tests: real ``sitl`` and ``agentd`` processes, real Zenoh and MAVLink on 127.0.0.1.

One 4-vehicle fleet flies the example mission. We check what a user relies on:
every target gets visited, no target is ever committed by two vehicles at the
same time (from the daemons' commitment logs), what each autopilot holds is the
vehicle's agreed plan (downloaded from the sitl over MAVLink, compared with the
daemon's status), and a daemon killed with SIGKILL and restarted without its
mission file resumes from its state dir and flies on.
"""

from __future__ import annotations

import asyncio
import math
import re
import time
from pathlib import Path

import pytest

from sitl.geo import enu_to_geo
from agentd.model.template import load_mission
from sitl.fleet import Fleet, query_status
from sitl.testing import MavClient

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
SPEEDUP = 8.0
COMMIT = re.compile(r"commitment\.(start|end) target=(\S+) t=([0-9.]+)")


def status(fleet: Fleet, timeout: float = 1.0) -> dict[int, dict]:
    return asyncio.run(query_status(fleet, timeout=timeout))


def observed_targets(fleet: Fleet) -> set[str]:
    seen: set[str] = set()
    for vid in fleet.vehicles:
        path = fleet.state_dir(vid) / "observations.jsonl"
        if path.exists():
            seen |= set(re.findall(r'"target":\s*"([^"]+)"', path.read_text()))
    return seen


def commitment_intervals(fleet: Fleet, now: float) -> dict[str, list[tuple[float, float, int]]]:
    """Per target, the (start, end, vehicle) intervals of every daemon's commitments, from the logs."""
    out: dict[str, list[tuple[float, float, int]]] = {}
    for vid in fleet.vehicles:
        open_: dict[str, float] = {}
        for kind, target, t in COMMIT.findall(fleet.log(f"agentd-{vid}")):
            if kind == "start":
                open_[target] = float(t)
            elif target in open_:
                out.setdefault(target, []).append((open_.pop(target), float(t), vid))
        for target, start in open_.items():
            out.setdefault(target, []).append((start, now, vid))
    return out


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    f = Fleet(mission=MISSION, workdir=tmp_path_factory.mktemp("fleet"), vehicles=[1, 2, 3, 4], speedup=SPEEDUP)
    with f:
        yield f


def test_every_target_visited_and_never_committed_twice(fleet: Fleet) -> None:
    targets = {t.id for t in load_mission(MISSION).targets}
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and observed_targets(fleet) != targets:
        time.sleep(1.0)
        for vid in fleet.vehicles:
            assert fleet.agents[vid].poll() is None, fleet.log(f"agentd-{vid}")[-2000:]
    assert observed_targets(fleet) == targets, f"never visited: {targets - observed_targets(fleet)}"
    intervals = commitment_intervals(fleet, fleet.mission_time())
    assert intervals, "the daemons logged no commitment"
    for target, spans in intervals.items():
        spans.sort()
        for (s1, e1, v1), (s2, e2, v2) in zip(spans, spans[1:]):
            assert v1 == v2 or s2 >= e1 - 1e-6, f"{target} committed by {v1} ({s1}-{e1}) and {v2} ({s2}-{e2})"


def test_autopilot_mission_matches_the_agreed_plan(fleet: Fleet) -> None:
    mission = load_mission(MISSION)
    positions = {t.id: t.position for t in mission.targets}
    checked = 0
    deadline = time.monotonic() + 60
    while checked < len(fleet.vehicles) and time.monotonic() < deadline:
        checked = 0
        for vid, st in status(fleet).items():
            committed = st["committed"]
            if committed is None or st["mavlink_target"] != committed:
                continue
            with MavClient(vehicle=("127.0.0.1", fleet.mav_ports[vid][0])) as gcs:
                try:
                    items = gcs.download(vid, timeout=2.0)
                except AssertionError:
                    continue  # the daemon was uploading at that moment: try again
            after = status(fleet)[vid]
            if after["mavlink_target"] != committed:
                continue  # the plan moved on meanwhile
            waypoints = [it for it in items if it.command == 16]
            assert [[w.x, w.y] for w in waypoints] == [[m[0], m[1]] for m in after["mavlink_mission"]]
            lat, lon = enu_to_geo(mission.origin, *positions[committed])
            last = waypoints[-1]
            assert math.isclose(last.x / 1e7, lat, abs_tol=2e-7) and math.isclose(last.y / 1e7, lon, abs_tol=2e-7)
            assert last.param1 == pytest.approx(mission.t_obs)  # hold = the observation time
            assert after["itinerary"][0][0] == committed
            checked += 1
        time.sleep(0.5)
    assert checked == len(fleet.vehicles), "not every vehicle's autopilot mission could be checked"


def test_killed_daemon_resumes_from_its_state_dir(fleet: Fleet) -> None:
    vid = fleet.vehicles[-1]
    before = status(fleet)[vid]["counters"]["observations_published"]
    assert before >= 1
    fleet.stop_agent(vid, kill=True)
    # restart without the mission file and without any GCS: the state dir must be enough
    fleet.start_agent(vid, with_mission=False)
    deadline = time.monotonic() + 60
    st: dict = {}
    while time.monotonic() < deadline:
        time.sleep(1.0)
        st = status(fleet).get(vid, {})
        if st and st["counters"]["observations_published"] > before:
            break
    assert st.get("mission") == "example" and st.get("revision") == 1, st
    assert st["counters"]["observations_published"] > before, "the restarted daemon did not fly on"
    assert "agent.started" in fleet.log(f"agentd-{vid}")
