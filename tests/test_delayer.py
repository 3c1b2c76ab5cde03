"""The NFQUEUE delayer's logic (sitl/fleet/delayer.py) with packets that only record their verdict: order, delay, bounds."""

from __future__ import annotations

import json
import socket
import time

import pytest

from sitl.fleet.delayer import Delayer, load_delays


class Packet:
    def __init__(self, dst: str) -> None:
        self.header = bytes(16) + socket.inet_aton(dst)
        self.accepted_at: float | None = None

    def get_payload(self) -> bytes:
        return self.header

    def accept(self) -> None:
        self.accepted_at = time.monotonic()


def test_packets_are_held_for_their_destination_delay_in_order() -> None:
    d = Delayer({"10.77.1.12": 30.0})
    t0 = time.monotonic()
    delayed = [Packet("10.77.1.12") for _ in range(5)]
    other = Packet("10.77.1.13")
    for p in delayed:
        d.on_packet(p)
    d.on_packet(other)
    assert other.accepted_at is not None  # no delay for it: straight through
    assert all(p.accepted_at is None for p in delayed)
    wait = d.release_due(time.monotonic())
    assert wait is not None and 0 < wait <= 0.03
    while d.held:
        time.sleep(0.002)
        d.release_due(time.monotonic())
    times = [p.accepted_at for p in delayed]
    assert times == sorted(times)  # FIFO: TCP sees latency, not reordering
    assert all(t - t0 >= 0.03 for t in times)
    assert d.counters["queued"] == d.counters["released"] == 5


def test_a_runt_packet_goes_through_and_is_counted() -> None:
    d = Delayer({})
    p = Packet("10.0.0.1")
    p.header = b"\x45"
    d.on_packet(p)
    assert p.accepted_at is not None and d.counters["malformed"] == 1


def test_release_all_lets_everything_go() -> None:
    d = Delayer({"10.77.1.12": 5000.0})
    ps = [Packet("10.77.1.12") for _ in range(3)]
    for p in ps:
        d.on_packet(p)
    d.release_all()
    assert all(p.accepted_at is not None for p in ps) and not d.held


def test_config_is_checked(tmp_path) -> None:
    path = tmp_path / "d.json"
    path.write_text(json.dumps({"10.77.1.12": 50}))
    assert load_delays(path) == {"10.77.1.12": 50.0}
    for bad, what in (({"10.77.1.12": -1}, "delay"), ({"10.77.1.12": 1e6}, "delay"), ({"not-an-ip": 5}, ""),
                      ([1, 2], "object")):
        path.write_text(json.dumps(bad))
        with pytest.raises((ValueError, OSError)):
            load_delays(path)
