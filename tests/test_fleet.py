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
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from shapely.geometry import LineString, Polygon

from agentd.geo import enu_to_geo, geo_to_enu
from agentd.security import generate_keypair
from agentd.model.template import load_mission
from sitl.fleet import Fleet, query_status
from sitl.fleet.fieldrun import commitment_intervals
from sitl.testing import MavClient, wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
SPEEDUP = 8.0


def status(fleet: Fleet, timeout: float = 1.0) -> dict[int, dict]:
    return asyncio.run(query_status(fleet, timeout=timeout))


def observed_targets(fleet: Fleet) -> set[str]:
    seen: set[str] = set()
    for vid in fleet.vehicles:
        path = fleet.state_dir(vid) / "observations.jsonl"
        if path.exists():
            seen |= set(re.findall(r'"target":\s*"([^"]+)"', path.read_text()))
    return seen


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory):
    work = tmp_path_factory.mktemp("fleet")
    generate_keypair(work / "keys", "gcs")
    generate_keypair(work / "keys", "intruder")
    f = Fleet(mission=MISSION, workdir=work, vehicles=[1, 2, 3, 4], speedup=SPEEDUP, trusted_keys=work / "keys" / "gcs.pub")
    with f:
        yield f


def gcs(fleet: Fleet, *args: str) -> subprocess.CompletedProcess[str]:
    connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
    return subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, *connect, *args],
                          capture_output=True, text=True, timeout=60)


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
    checked: set[int] = set()  # each vehicle is checked once, at a moment its plan held still
    deadline = time.monotonic() + 90
    while checked != set(fleet.vehicles) and time.monotonic() < deadline:
        for vid, st in status(fleet).items():
            committed = st["committed"]
            if vid in checked:
                continue
            if committed is None or st["mavlink_target"] != committed:
                continue
            with MavClient(vehicle=("127.0.0.1", fleet.mav_ports[vid][0])) as gcs:
                try:
                    items = gcs.download(vid, timeout=2.0)
                except AssertionError:
                    continue  # the daemon was uploading at that moment: try again
            after = status(fleet)[vid]
            if after["mavlink_target"] != committed or after["mavlink_mission"] != st["mavlink_mission"]:
                continue  # the plan moved on (or was re-uploaded) while we downloaded: sample again
            waypoints = [it for it in items if it.command == 16]
            assert [[w.x, w.y] for w in waypoints] == [[m[0], m[1]] for m in after["mavlink_mission"]]
            lat, lon = enu_to_geo(mission.origin, *positions[committed])
            last = waypoints[-1]
            assert math.isclose(last.x / 1e7, lat, abs_tol=2e-7) and math.isclose(last.y / 1e7, lon, abs_tol=2e-7)
            assert last.param1 == pytest.approx(mission.t_obs)  # hold = the observation time
            assert after["itinerary"][0][0] == committed
            checked.add(vid)
        time.sleep(0.2)
    assert checked == set(fleet.vehicles), f"autopilot missions never checked for {set(fleet.vehicles) - checked}"


ZONE = [(300.0, 430.0), (380.0, 430.0), (380.0, 470.0), (300.0, 470.0)]


def test_forged_commands_are_rejected_and_change_nothing(fleet: Fleet) -> None:
    keys = fleet.workdir / "keys"
    r = gcs(fleet, "rtl", "--vehicle", "all", "--key", str(keys / "intruder.key"))
    assert r.returncode == 0, r.stderr  # the GCS side cannot know; the vehicles must refuse it
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline:
        st = status(fleet)
        if len(st) == 4 and all(s["counters"].get("rejected_gcs", 0) >= 1 for s in st.values()):
            break
        time.sleep(0.5)
    assert all(s["counters"]["rejected_gcs"] >= 1 for s in st.values()), {v: s["counters"] for v, s in st.items()}
    assert not any(s["recalled"] or s["mode"] == "AUTO.RTL" for s in st.values())
    assert "security.rejected reason=unknown_key" in fleet.log("agentd-1")


def test_a_new_no_fly_zone_is_flown_around(fleet: Fleet) -> None:
    mission = load_mission(MISSION)
    keys = fleet.workdir / "keys"
    polygon = " ".join(f"{x:g},{y:g}" for x, y in ZONE)
    r = gcs(fleet, "nfz", "add", "--id", "crane", "--polygon", polygon, "--key", str(keys / "gcs.key"))
    assert r.returncode == 0, r.stderr
    zone = Polygon(ZONE)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not all(
            "constraint.added kind=nfz id=crane" in fleet.log(f"agentd-{v}") for v in fleet.vehicles):
        time.sleep(0.5)
    assert all("constraint.added kind=nfz id=crane" in fleet.log(f"agentd-{v}") for v in fleet.vehicles)
    time.sleep(1.0)  # Safe-Path reroutes within one reaction
    legs = 0
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and legs < 8:
        for vid, st in status(fleet).items():
            wps = [geo_to_enu(mission.origin, x / 1e7, y / 1e7) for x, y, *_ in st["mavlink_mission"]]
            if st["position"] and wps:
                # the uploaded path between its waypoints (the first corners may already be behind the vehicle)
                points = [tuple(w) for w in wps] if len(wps) > 1 else [tuple(st["position"]), tuple(wps[0])]
                leg = LineString(points)
                assert not leg.crosses(zone) and not leg.within(zone), f"vehicle {vid} flies through the new zone"
                legs += 1
        time.sleep(0.5)
    assert legs >= 8


async def _publish_garbage(fleet: Fleet) -> None:
    from agentd.transport.keys import Keys
    from agentd.transport.zenoh_transport import ZenohTransport, make_config

    keys = Keys(fleet.fleet)
    t = await ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"],
                                              connect=[fleet.endpoint(v) for v in fleet.vehicles]))
    try:
        await asyncio.sleep(1.0)  # let the session meet its peers
        for payload in (b"\xc1garbage", b"", b"\x93\x01\x02\x03", b"\x80" * 100):
            await t.publish(keys.proposal(9), payload)
            await t.publish(keys.obs(9), payload)
            await t.publish(keys.mission(), payload)
        await asyncio.sleep(0.5)
    finally:
        await t.close()


def test_malformed_messages_are_dropped_counted_and_logged(fleet: Fleet) -> None:
    every = set(fleet.vehicles)

    def everyone() -> dict[int, dict]:
        """One status query is one fresh Zenoh session, which may miss a peer it has not met yet: ask again."""
        return wait_until(lambda: (st := status(fleet)).keys() == every and st, 10) or status(fleet)

    before = {v: s["counters"] for v, s in everyone().items()}

    def counted(st: dict[int, dict]) -> bool:
        return st.keys() == every and all(s["counters"]["dropped_messages"] >= before[v]["dropped_messages"] + 8
                                          and s["counters"]["rejected_gcs"] > before[v]["rejected_gcs"]
                                          for v, s in st.items())

    # A fresh session drops what it puts before it has met a daemon's subscribers (Zenoh filters at the
    # writer), so one round can miss a daemon on a loaded machine: send the garbage again, at most 4 rounds.
    after: dict[int, dict] = {}
    for _ in range(4):
        asyncio.run(_publish_garbage(fleet))
        assert all(fleet.agents[v].poll() is None for v in every), "a daemon died of garbage"
        # a loaded machine may still be working through the garbage when the first status answers: poll
        after = wait_until(lambda: st if counted(st := everyone()) else None, 10) or everyone()
        if counted(after):
            break
    assert set(after) == every, "a daemon stopped answering after the garbage"
    for vid, st in after.items():
        c, b = st["counters"], before[vid]
        assert c["dropped_messages"] >= b["dropped_messages"] + 8, (vid, c)
        assert c["rejected_gcs"] > b["rejected_gcs"], (vid, c)
    assert "message.dropped kind=proposal" in fleet.log("agentd-1")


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
    assert "store.resumed observations=" in fleet.log(f"agentd-{vid}")
    # the operator's in-flight no-fly zone (an earlier test) survived the restart too
    assert "store.resumed constraints=1" in fleet.log(f"agentd-{vid}")
    assert fleet.log(f"agentd-{vid}").count("constraint.added kind=nfz id=crane") == 2


def test_a_replacement_vehicle_gets_the_zones_added_before_it_joined(fleet: Fleet) -> None:
    vid = 3
    fleet.stop_agent(vid, kill=True)
    shutil.rmtree(fleet.state_dir(vid))  # a new airframe: the mission file preloaded, nothing else
    start = len(fleet.log(f"agentd-{vid}"))
    fleet.start_agent(vid)
    st = wait_until(lambda: status(fleet).get(vid, {}).get("constraints") == ["crane"] and status(fleet)[vid], 30)
    assert st, f"the replacement never learnt the in-flight zone: {status(fleet).get(vid)}"
    assert re.search(r"constraint\.recovered from=vehicle-\d kind=nfz_add id=crane", fleet.log(f"agentd-{vid}")[start:])
    # the whole fleet agrees on the zone set again: the same digest everywhere, so no more catch-up queries
    assert wait_until(lambda: len({tuple(s["constraints"]) for s in status(fleet).values()}) == 1, 10)
    time.sleep(3.0)  # one query interval for any in flight
    before = {v: s["counters"]["catchup_queries"] for v, s in status(fleet).items()}
    time.sleep(3.0)
    assert {v: s["counters"]["catchup_queries"] for v, s in status(fleet).items()} == before


def test_a_vehicle_cut_off_during_an_upload_and_a_new_zone_catches_up(fleet: Fleet) -> None:
    """Vehicle 2 stalls past the Zenoh lease (its links drop) while the GCS uploads revision 2 and adds a zone."""
    vid, keys = 2, fleet.workdir / "keys"
    proc = fleet.agents[vid]
    os.killpg(proc.pid, signal.SIGSTOP)
    try:
        time.sleep(3.0)  # three leases: its peers have closed their sessions with it
        r = gcs(fleet, "--timeout", "8", "upload", str(fleet.mission), "--key", str(keys / "gcs.key"))  # keyed copy
        assert r.returncode == 0, r.stdout + r.stderr
        assert "3 of 4 vehicles run revision" in r.stdout, r.stdout
        revision = int(re.search(r"revision (\d+) signed", r.stdout).group(1))  # type: ignore[union-attr]
        polygon = " ".join(f"{x:g},{y:g}" for x, y in FENCE)
        r = gcs(fleet, "--timeout", "4", "nfz", "add", "--id", "fence", "--polygon", polygon, "--key", str(keys / "gcs.key"))
        assert r.returncode == 0, r.stderr
        time.sleep(1.0)
    finally:
        os.killpg(proc.pid, signal.SIGCONT)
    st = wait_until(lambda: status(fleet).get(vid, {}).get("constraints") == ["fence"] and status(fleet)[vid], 30)
    assert st, f"vehicle {vid} never caught up: {status(fleet).get(vid)}"
    assert st["revision"] == revision
    log_ = fleet.log(f"agentd-{vid}")
    assert re.search(r"constraint\.recovered from=vehicle-\d kind=nfz_add id=fence", log_), "the zone came live, not from a peer"
    assert fleet.agents[vid].poll() is None



def test_a_lifted_zone_is_lifted_everywhere(fleet: Fleet) -> None:
    keys = fleet.workdir / "keys"
    r = gcs(fleet, "nfz", "remove", "--id", "fence", "--key", str(keys / "gcs.key"))
    assert r.returncode == 0, r.stderr
    assert wait_until(lambda: all(s["constraints"] == [] for s in status(fleet).values()), 20), \
        {v: s["constraints"] for v, s in status(fleet).items()}
    assert all("constraint.lifted kind=nfz id=fence" in fleet.log(f"agentd-{v}") for v in fleet.vehicles)
    # a template zone cannot be lifted by command: every vehicle refuses it and keeps flying around it
    before = {v: s["counters"]["rejected_gcs"] for v, s in status(fleet).items()}
    r = gcs(fleet, "nfz", "remove", "--id", "block-a", "--key", str(keys / "gcs.key"))
    assert r.returncode == 0, r.stderr
    assert wait_until(lambda: all(s["counters"]["rejected_gcs"] > before[v] for v, s in status(fleet).items()), 20)
    assert "zone of the mission template" in fleet.log("agentd-1")


FENCE = [(420.0, 500.0), (470.0, 500.0), (470.0, 540.0), (420.0, 540.0)]
