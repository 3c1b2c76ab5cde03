"""Per-peer link figures (agentd/daemon/links.py): one-way delay, NTP-style round trip, bounds; pure, no clock."""

from __future__ import annotations

import random

import pytest

from agentd import wire
from agentd.daemon.links import MAX_PEERS, LinkMonitor, percentile


def test_one_way_delay_percentiles_in_wall_ms_at_any_speedup() -> None:
    rng = random.Random(7)
    m = LinkMonitor(speedup=5.0)
    delays = [0.02 + rng.random() * 0.01 for _ in range(100)] + [0.2]  # wall seconds; one late packet
    t = 100.0
    for d in delays:
        m.heard(2, sent_at=t, received_at=t + d * 5.0)  # mission seconds run 5x faster
        t += 1.0
    snap = m.snapshot(t)["2"]
    assert snap["heard"] == 101
    assert 20.0 <= snap["delay_ms_p50"] <= 30.0
    assert snap["delay_ms_p99"] >= 29.0 and snap["delay_ms_p99"] <= 200.0
    assert snap["rtt_ms_p50"] is None  # no echo yet


def test_round_trip_needs_no_synchronised_clock() -> None:
    """A's clock is 3 s ahead of B's: one-way figures are off, the echoed round trip is exact."""
    a, b = LinkMonitor(), LinkMonitor()
    skew = 3.0
    for k in range(10):
        t_b = 10.0 + k  # B sends a state at its time t_b; 40 ms to reach A
        a.state(2, sent_at=t_b, received_at=t_b + skew + 0.040, echo=(), me=1)
        # A holds it 0.3 s, then its state echoes it; 40 ms back to B
        t_a = t_b + skew + 0.340
        echo = a.echoes(t_a)
        assert echo == ((2, t_b, pytest.approx(0.3)),)
        b.state(1, sent_at=t_a, received_at=t_a - skew + 0.040, echo=echo, me=2)
    assert b.snapshot(30.0)["1"]["rtt_ms_p50"] == pytest.approx(80.0, abs=0.01)


def test_echo_for_another_vehicle_is_not_our_round_trip() -> None:
    m = LinkMonitor()
    m.state(2, sent_at=1.0, received_at=1.05, echo=((3, 0.5, 0.1),), me=1)
    assert m.snapshot(2.0)["2"]["rtt_ms_p50"] is None


def test_implausible_samples_are_rejected_and_the_table_is_bounded() -> None:
    m = LinkMonitor()
    m.heard(2, sent_at=100.0, received_at=10.0)  # from the future: a clock step or a replay
    m.heard(2, sent_at=0.0, received_at=1e6)  # days late
    m.heard(2, sent_at=float("nan"), received_at=1.0)
    assert m.rejected == 3 and m.snapshot(1.0)["2"]["heard"] == 0
    for peer in range(MAX_PEERS + 50):
        m.heard(peer, 1.0, 1.01)
    assert len(m.peers) == MAX_PEERS
    with pytest.raises(ValueError, match="speedup"):
        LinkMonitor(speedup=0)


def test_percentile_nearest_rank() -> None:
    assert percentile([3.0, 1.0, 2.0], 0.5) == 2.0
    assert percentile(list(range(1, 101)), 0.99) == 99
    assert percentile([5.0], 0.99) == 5.0


def test_state_echo_on_the_wire_is_validated_and_optional() -> None:
    s = wire.VehicleState(vehicle=1, t=2.0, position=(0.0, 0.0), alt=50.0, fuel=90.0, mode="AUTO.MISSION",
                          intention="idle", committed=None, epoch=1, revision=1, constraints="",
                          echo=((2, 1.5, 0.25),))
    assert wire.decode(wire.encode(s)) == s
    body = wire.to_body(s)
    del body["echo"]  # an older daemon's state: still accepted, with no echo
    old = wire.decode(wire.envelope_bytes("state", body, 1))
    assert isinstance(old, wire.VehicleState) and old.echo == ()
    for bad in ([[2, 1.5]], [[2, 1.5, -1.0]], [["x", 1.0, 0.0]], [[2, 1.0, 0.0]] * 65):
        body["echo"] = bad
        with pytest.raises(wire.MessageRejected, match="echo"):
            wire.decode(wire.envelope_bytes("state", body, 1))
