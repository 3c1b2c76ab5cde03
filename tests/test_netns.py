"""The network-namespace harness: what it injects is what the links do, and it leaves nothing behind.

Then the lease fix with real daemons: a 4-vehicle fleet, each vehicle (sitl +
agentd) in its own namespace; after a 2+2 cut every daemon drops the peers
across it within about one lease (it took ~10 s while each pair was dialed
from both sides), and after the heal the halves see each other again at once.
Needs root, ``ip``, ``iptables`` and NetfilterQueue (``make setup``); skipped
only when not root.
"""

from __future__ import annotations

import os
import re
import statistics
import subprocess
import time
from datetime import datetime
from pathlib import Path

import pytest

from sitl.fleet import Fleet
from sitl.fleet.netns import GCS, Netns, available
from sitl.testing import wait_until

pytestmark = [pytest.mark.netns,
              pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root")]

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def namespaces() -> set[str]:
    return set(subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.split())


def test_tools_are_installed() -> None:
    assert available() is None, available()


def test_the_delay_injected_is_the_delay_measured() -> None:
    with Netns(hosts=[1, 2]) as n:
        clean = statistics.median(n.udp_rtt_ms(1, 2))
        n.set_links(delay_ms=50)
        rtts = n.udp_rtt_ms(1, 2, count=30)
        assert len(rtts) == 30
        # 50 ms each way; the delayer adds scheduling jitter on a loaded machine, never less than the delay
        assert 100 <= statistics.median(rtts) <= 100 + clean + 15, rtts
        assert min(rtts) >= 99.0, rtts
        n.set_links(delay_ms=20, among=[1, 2])
        assert 40 <= statistics.median(n.udp_rtt_ms(1, 2)) <= 55
        n.link(1, 2).delay_ms = 0.0  # asymmetric: only 2 -> 1 delayed
        n.apply()
        assert 20 <= statistics.median(n.udp_rtt_ms(1, 2)) <= 35


def test_loss_partition_heal_and_cleanup() -> None:
    before = namespaces()
    with Netns(hosts=[1, 2, 3, GCS]) as n:
        made = namespaces() - before
        assert made == {n.ns(h) for h in (1, 2, 3, GCS)} | {f"{n.prefix}-hub"}
        n.set_links(loss=0.3)
        got = len(n.udp_rtt_ms(1, 2, count=80, timeout=0.15))
        assert 20 <= got <= 62, got  # 0.7 * 0.7 of 80 = 39 expected round trips
        n.set_links(loss=0.0)
        n.partition([1, 2], [3])
        assert len(n.udp_rtt_ms(1, 2, count=5, timeout=0.3)) == 5  # same side
        assert n.udp_rtt_ms(1, 3, count=3, timeout=0.3) == []  # across the cut
        assert len(n.udp_rtt_ms(GCS, 3, count=3, timeout=0.3)) == 3  # a host in no group keeps its links
        n.heal()
        assert len(n.udp_rtt_ms(1, 3, count=3, timeout=0.3)) == 3
    assert namespaces() == before


def test_everything_is_removed_after_a_failure() -> None:
    before = namespaces()
    with pytest.raises(RuntimeError, match="boom"):
        with Netns(hosts=[1, 2]) as n:
            n.set_links(delay_ms=10)  # a delayer process is running
            delayer = n._delayers[1]
            raise RuntimeError("boom")
    assert namespaces() == before
    assert delayer.poll() is not None


def test_bad_link_values_are_refused() -> None:
    with pytest.raises(ValueError, match="delay_ms"):
        Netns(hosts=[1]).set_links(delay_ms=-1)
    with pytest.raises(ValueError, match="loss"):
        Netns(hosts=[1]).set_links(loss=1.5)
    with pytest.raises(ValueError, match="vehicle hosts"):
        Netns(hosts=[0, 2])


PRESENCE = re.compile(r"^(\S+ \S+) v(\d+) INFO \S+ liveliness\.(up|down) key=\S+/v/(\d+)/alive", re.M)


def presence(fleet: Fleet) -> list[tuple[float, int, str, int]]:
    """(wall time, daemon, "up"/"down", peer) of every presence change the daemons logged."""
    out = []
    for vid in fleet.vehicles:
        for stamp, me, what, peer in PRESENCE.findall(fleet.log(f"agentd-{vid}")):
            t = datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f").timestamp()
            out.append((t, int(me), what, int(peer)))
    return out


def last_change(fleet: Fleet, pairs: set[tuple[int, int]], what: str, since: float) -> float | None:
    """When the last of ``pairs`` (daemon, peer) logged ``what`` after ``since``; None while one has not."""
    times: dict[tuple[int, int], float] = {}
    for t, me, w, peer in presence(fleet):
        if w == what and t >= since and (me, peer) in pairs:
            times.setdefault((me, peer), t)
    return max(times.values()) if set(times) == pairs else None


def test_a_peer_across_a_cut_is_dropped_within_about_one_lease(tmp_path: Path) -> None:
    vehicles = [1, 2, 3, 4]
    across = {(a, b) for a in vehicles for b in vehicles if (a <= 2) != (b <= 2)}
    with Netns(hosts=[*vehicles, GCS]) as n, \
            Fleet(mission=MISSION, workdir=tmp_path, vehicles=vehicles, speedup=5.0, netns=n) as fleet:
        everyone = {(a, b) for a in vehicles for b in vehicles if a != b}
        assert wait_until(lambda: last_change(fleet, everyone, "up", 0.0), 60), presence(fleet)
        time.sleep(2.0)
        cut_at = time.time()
        n.partition([1, 2], [3, 4])
        dropped = wait_until(lambda: last_change(fleet, across, "down", cut_at), 20, every=0.2)
        assert dropped, f"the peers across the cut were never dropped: {presence(fleet)}"
        # lease 1 s; it took ~10 s while each pair was dialed from both sides
        assert dropped - cut_at < 2.0, f"dropped {dropped - cut_at:.2f} s after the cut"
        same = {(a, b) for a, b in everyone - across}
        assert not [p for p in presence(fleet) if p[0] >= cut_at and (p[1], p[3]) in same], "a half split up"
        heal_at = time.time()
        n.heal()
        merged = wait_until(lambda: last_change(fleet, across, "up", heal_at), 20, every=0.2)
        assert merged and merged - heal_at < 4.0, f"the halves did not meet again: {presence(fleet)}"
