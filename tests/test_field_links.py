"""Field links (issue 8): a 4-vehicle fleet, each vehicle (sitl + agentd) in its own network namespace.

Real processes over real Zenoh between namespaces linked by a bridge (distinct
addresses, no loopback shortcut), MAVLink on each namespace's own loopback.
One fleet for the module; each test puts its links into one condition (one-way
delay by an NFQUEUE delayer, loss by ``iptables -m statistic``, a 2+2 cut, a
daemon frozen with SIGSTOP), flies a window and checks, from the daemons' own
records, what a user relies on:

* the fleet keeps observing: at least ``MIN_OBS_PER_MIN`` observations per wall
  minute (the clean 4-vehicle rate is 47-68, bench/bench_field_links.py);
* no target starves: none left unobserved longer than ``STARVE_S`` mission s;
* no double commitment: no two vehicles' commitment intervals to one target
  overlap (``commitment.start`` / ``commitment.end`` in the daemons' logs).

Needs root (namespaces, iptables); skipped only when not root.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from agentd.model.template import load_mission
from sitl.fleet import Fleet
from sitl.fleet.fieldrun import double_commitments, longest_gap, measure, own_observations, statuses, wait_flying
from sitl.fleet.netns import GCS, Netns

pytestmark = [pytest.mark.field_links, pytest.mark.fleet,
              pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root")]

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
VEHICLES = [1, 2, 3, 4]
SPEEDUP = 5.0  # the demo's, and the measurements
WINDOW_S = 36.0  # wall seconds measured per condition (180 mission s at x5: longer than STARVE_S)
MIN_OBS_PER_MIN = 25.0  # about half the clean rate: "keeps observing", not "unharmed"
# mission s (30 wall s): longest a target may go unobserved. The patrol plan of the example mission gives its
# least likely targets planned gaps of up to 61 s once the tower gets busier at 300 s (and re-plans then);
# the bound allows one re-plan's transient on top: about 2.5x the longest planned gap.
STARVE_S = 150.0
RECONNECT_S = 10.0  # wall seconds for the halves to meet again after a heal (Zenoh's 1 s connect retry, and load)


@pytest.fixture(scope="module")
def field(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Netns, Fleet]]:
    work = tmp_path_factory.mktemp("field")
    with Netns(hosts=[*VEHICLES, GCS]) as net, \
            Fleet(mission=MISSION, workdir=work, vehicles=VEHICLES, speedup=SPEEDUP, netns=net) as fleet:
        assert wait_flying(fleet, 90), {v: fleet.log(f"agentd-{v}")[-1500:] for v in VEHICLES}
        yield net, fleet


@pytest.fixture
def links(field: tuple[Netns, Fleet]) -> Iterator[tuple[Netns, Fleet]]:
    """The module's fleet, its links put back to clean after each test, whatever happened."""
    net, fleet = field
    yield net, fleet
    for vid in VEHICLES:
        proc = fleet.agents.get(vid)
        if proc is not None and proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
    net.heal()
    net.set_links(delay_ms=0, loss=0, among=VEHICLES)


def alive(fleet: Fleet) -> None:
    for vid in VEHICLES:
        assert fleet.agents[vid].poll() is None, fleet.log(f"agentd-{vid}")[-2000:]
        assert fleet.sitl[vid].poll() is None, fleet.log(f"sitl-{vid}")[-2000:]


def check_window(fleet: Fleet, seconds: float = WINDOW_S, *, doubles_after: float | None = None) -> dict:
    """Fly ``seconds``; assert the fleet kept observing, starved no target and committed no target twice."""
    assert seconds * SPEEDUP > STARVE_S, "a window shorter than the starvation bound could not see a starved target"
    w = measure(fleet, seconds, alive=lambda: alive(fleet))
    s = w.summary(len(VEHICLES))
    targets = [t.id for t in load_mission(MISSION).targets]
    starved, gap = longest_gap(w.observations, targets, w.start.t, w.end.t)
    assert s["obs_per_min"] >= MIN_OBS_PER_MIN, f"the fleet stopped observing: {s}"
    assert gap <= STARVE_S, f"{starved} unobserved for {gap:.0f} mission s (bound {STARVE_S:g}): {s}"
    doubles = double_commitments(fleet, fleet.mission_time(), after=w.start.t if doubles_after is None else doubles_after)
    assert not doubles, f"double commitments: {doubles}"
    return s


def test_each_vehicle_flies_its_own_altitude_layer(links: tuple[Netns, Fleet]) -> None:
    _, fleet = links
    mission = load_mission(MISSION)
    seen: dict[int, set[float]] = {}
    deadline = time.monotonic() + 60
    while len(seen) < len(VEHICLES) and time.monotonic() < deadline:
        for vid, st in statuses(fleet).items():
            items = st.get("mavlink_mission") or []
            if items:
                seen[vid] = {round(float(item[2]), 2) for item in items}  # what was uploaded over MAVLink
        time.sleep(0.5)
    assert len(seen) >= 2, f"fewer than two vehicles uploaded a leg: {seen}"
    for vid, alts in seen.items():
        assert alts == {mission.altitude_of(vid)}, (vid, alts)
    assert len({min(a) for a in seen.values()}) == len(seen), f"two vehicles share an altitude: {seen}"


def test_status_shows_the_link_figures_of_every_peer(links: tuple[Netns, Fleet]) -> None:
    net, fleet = links
    net.set_links(delay_ms=20, among=VEHICLES)

    def delayed(st: dict[int, dict]) -> bool:  # figures over each peer's last 200 samples: wait for new ones
        return set(st) == set(VEHICLES) and all(
            (l.get("delay_ms_p50") or 0) >= 19.0 and (l.get("rtt_ms_p50") or 0) >= 39.0
            for s in st.values() for l in s["links"].values())

    deadline = time.monotonic() + 60
    time.sleep(8)  # a few dozen states each way
    while not delayed(st := statuses(fleet)) and time.monotonic() < deadline:
        time.sleep(2)
    assert set(st) == set(VEHICLES), sorted(st)
    for vid, s in st.items():
        links_ = s["links"]
        assert set(links_) == {str(v) for v in VEHICLES if v != vid}, links_
        for peer, l in links_.items():
            assert l["delay_ms_p50"] >= 19.0, (vid, peer, l)  # injected 20 ms one way: never less
            assert l["rtt_ms_p50"] is not None and l["rtt_ms_p50"] >= 39.0, (vid, peer, l)


def test_50_ms_one_way_delay(links: tuple[Netns, Fleet]) -> None:
    net, fleet = links
    net.set_links(delay_ms=50, among=VEHICLES)
    check_window(fleet)


def test_100_ms_one_way_delay(links: tuple[Netns, Fleet]) -> None:
    net, fleet = links
    net.set_links(delay_ms=100, among=VEHICLES)
    check_window(fleet)


def test_10_percent_loss_and_50_ms(links: tuple[Netns, Fleet]) -> None:
    net, fleet = links
    net.set_links(delay_ms=50, loss=0.10, among=VEHICLES)
    check_window(fleet)


def test_partition_2_2_then_heal(links: tuple[Netns, Fleet]) -> None:
    """Each half keeps observing on its own; after the heal, no double commitment once the halves have met."""
    net, fleet = links
    epoch_s = load_mission(MISSION).epoch_s
    net.partition([1, 2], [3, 4])
    cut_t = fleet.mission_time()
    measure(fleet, 20.0, alive=lambda: alive(fleet))
    during = [o for o in own_observations(fleet) if o[2] >= cut_t + 2 * epoch_s]
    assert {v for v, _, _ in during} & {1, 2} and {v for v, _, _ in during} & {3, 4}, \
        f"a half stopped observing during the cut: {during}"
    net.heal()
    healed_wall = time.monotonic()

    def met() -> bool:  # every daemon sees all its peers alive again
        st = statuses(fleet)
        return set(st) == set(VEHICLES) and all(set(s["peers_alive"]) == set(VEHICLES) - {v} for v, s in st.items())

    deadline = healed_wall + RECONNECT_S
    while not met():
        assert time.monotonic() < deadline, f"the halves had not met {RECONNECT_S:g} s after the heal"
        time.sleep(0.25)
    # once the halves hear each other, 2 epochs settle who keeps what: no double commitment may start after that
    merged_by = fleet.mission_time() + 2 * epoch_s
    # and they know what the other half observed during the cut (peers' states carry it), not only once every
    # target has been observed again: every daemon names the same last observation for each target, bar one
    # made in the last few seconds (its message may still be on its way)
    time.sleep(2.0)  # a few states each way
    st = statuses(fleet)
    now = fleet.mission_time()
    for tid in load_mission(MISSION).targets:
        known = {vid: s["last_observed"].get(tid.id) for vid, s in st.items()}
        newest = max((t for t in known.values() if t is not None), default=None)
        if newest is not None and now - newest > 5 * SPEEDUP:
            assert set(known.values()) == {newest}, f"{tid.id}: the halves still disagree on its last observation: {known}"
    check_window(fleet, doubles_after=merged_by)


def test_a_vehicle_frozen_15_s_is_not_flown_into(links: tuple[Netns, Fleet]) -> None:
    """SIGSTOP one daemon 15 s: its autopilot holds at its target; no peer may commit to that target meanwhile."""
    _, fleet = links
    frozen = 4
    stop_t = fleet.mission_time()
    os.kill(fleet.agents[frozen].pid, signal.SIGSTOP)
    try:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            time.sleep(1.0)
            alive(fleet)
    finally:
        os.kill(fleet.agents[frozen].pid, signal.SIGCONT)
    cont_t = fleet.mission_time()
    others = [o for o in own_observations(fleet) if stop_t <= o[2] <= cont_t and o[0] != frozen]
    per_min = len(others) * 60.0 / ((cont_t - stop_t) / SPEEDUP)
    assert per_min >= MIN_OBS_PER_MIN * 3 / 4, f"the other three stopped observing: {others}"
    doubles = double_commitments(fleet, fleet.mission_time(), after=stop_t)
    assert not doubles, f"a peer committed to the frozen vehicle's target: {doubles}"
