"""The network-namespace harness: what it injects is what the links do, and it leaves nothing behind.

Then the lease fix with real daemons: a 4-vehicle fleet, each vehicle (sitl +
agentd) in its own namespace; after a 2+2 cut every daemon drops the peers
across it within about one lease (it took ~10 s while each pair was dialed
from both sides), and after the heal the halves see each other again at once.
Needs root, ``ip``, ``iptables`` and NetfilterQueue (``make setup``); skipped
only when not root.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl.fleet import Fleet
from sitl.netns import GCS, Netns, available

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


# A status watcher in the GCS namespace: one Zenoh session, a status query every 0.25 s, one JSON line each.
WATCH = r"""
import asyncio, json, sys, time
from agentd import wire
from agentd.transport.keys import Keys
from agentd.transport.zenoh_transport import ZenohTransport, make_config

async def main(fleet, seconds, endpoints):
    t = await ZenohTransport.open(make_config(listen=[], connect=endpoints))
    end = time.time() + seconds
    while time.time() < end:
        replies = await t.query(Keys(fleet).status(), timeout=0.5)
        out = {}
        for _, p in replies:
            m = wire.decode(p)
            if isinstance(m, wire.StatusReply):
                out[m.vehicle] = m.status.get("peers_alive")
        print(json.dumps({"t": time.time(), "alive": out}), flush=True)
        await asyncio.sleep(0.25)
    await t.close()

asyncio.run(main(sys.argv[1], float(sys.argv[2]), sys.argv[3:]))
"""


def test_a_peer_across_a_cut_is_dropped_within_about_one_lease(tmp_path: Path) -> None:
    vehicles = [1, 2, 3, 4]
    with Netns(hosts=[*vehicles, GCS]) as n, \
            Fleet(mission=MISSION, workdir=tmp_path, vehicles=vehicles, speedup=5.0, netns=n) as fleet:
        watch = subprocess.Popen(n.exec_argv(GCS, [sys.executable, "-c", WATCH, fleet.fleet, "90",
                                                   *[fleet.endpoint(v) for v in vehicles]]),
                                 stdout=subprocess.PIPE, text=True)
        try:
            assert watch.stdout is not None
            full = {v: sorted(set(vehicles) - {v}) for v in vehicles}

            def until(pred, timeout: float) -> float | None:
                """The watcher's time of the first sample for which ``pred(alive)`` holds."""
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    line = watch.stdout.readline()
                    if not line:
                        return None
                    sample = json.loads(line)
                    if pred({int(k): v for k, v in sample["alive"].items()}):
                        return float(sample["t"])
                return None

            assert until(lambda a: a == full, 60) is not None, fleet.log("agentd-1")[-2000:]
            cut_at = time.time()
            n.partition([1, 2], [3, 4])
            halves = {1: [2], 2: [1], 3: [4], 4: [3]}
            dropped = until(lambda a: a == halves, 15)
            assert dropped is not None, "the peers across the cut were never dropped"
            # lease 1 s; plus the watcher's 0.25 s period and its query time
            assert dropped - cut_at < 2.5, f"dropped after {dropped - cut_at:.2f} s"
            heal_at = time.time()
            n.heal()
            merged = until(lambda a: a == full, 15)
            assert merged is not None and merged - heal_at < 4.0, "the halves did not see each other again"
        finally:
            watch.kill()
            watch.wait(5)
