"""Per-peer link quality from the messages themselves: one-way delay and round trip (pure: time passed in).

Every proposal and state a peer sends carries its send time on the shared
fleet clock (``sent_at`` / ``t``, mission seconds); the receive time minus it is
the one-way delay (exact on one machine, within the clock sync on a fleet of
GPS-disciplined clocks). The round trip needs no synchronised clocks: each
state a vehicle publishes echoes, per peer, the send time of the last state it
heard from that peer and how long it held it (NTP-style), so the peer computes
``rtt = (received_at - echoed_sent_at) - held``.

All times in are mission seconds; figures out are wall-clock milliseconds
(mission seconds divided by the speedup), because a link's latency is physical.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

WINDOW = 200  # samples kept per peer and kind: a few minutes of states at a few Hz
MAX_PEERS = 64  # peers tracked (and echoed); a flood of forged ids cannot grow the table past it
MAX_PLAUSIBLE_S = 60.0  # wall seconds; a "delay" beyond it is a clock step or a replay, not a link


def percentile(values: list[float], q: float) -> float:
    """The ``q``-quantile (0..1) of ``values`` by nearest rank (``values`` non-empty)."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q * len(ordered)) - 1))]


@dataclass
class PeerLink:
    """What we measured of one peer's link."""

    delays: deque[float] = field(default_factory=lambda: deque(maxlen=WINDOW))  # one-way, wall s
    rtts: deque[float] = field(default_factory=lambda: deque(maxlen=WINDOW))  # wall s
    heard: int = 0
    last_heard: float | None = None  # mission s
    last_state: tuple[float, float] | None = None  # (its sent_at, our received_at) of its last state


class LinkMonitor:
    """Link figures per peer, fed by the inbound handlers and read by the status reply."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not (speedup > 0 and math.isfinite(speedup)):
            raise ValueError(f"speedup must be a finite number > 0, got {speedup}")
        self.speedup = speedup
        self.peers: dict[int, PeerLink] = {}
        self.rejected = 0  # samples outside what a link can do (clock step, replay, garbage)

    def _peer(self, peer: int) -> PeerLink | None:
        link = self.peers.get(peer)
        if link is None and len(self.peers) < MAX_PEERS:
            link = self.peers[peer] = PeerLink()
        return link

    def _plausible(self, wall_s: float) -> bool:
        ok = math.isfinite(wall_s) and -1.0 <= wall_s <= MAX_PLAUSIBLE_S  # a little clock skew is not an error
        self.rejected += int(not ok)
        return ok

    def heard(self, peer: int, sent_at: float, received_at: float) -> None:
        """A proposal or state of ``peer`` sent at ``sent_at`` arrived at ``received_at``."""
        link = self._peer(peer)
        delay = (received_at - sent_at) / self.speedup
        if link is None or not self._plausible(delay):
            return
        link.delays.append(max(0.0, delay))
        link.heard += 1
        link.last_heard = received_at

    def state(self, peer: int, sent_at: float, received_at: float,
              echo: tuple[tuple[int, float, float], ...], me: int) -> None:
        """A state of ``peer``: a one-way sample, the send time to echo back, and our round trip if it echoes us."""
        self.heard(peer, sent_at, received_at)
        link = self.peers.get(peer)
        if link is None:
            return
        link.last_state = (sent_at, received_at)
        for vehicle, echoed_sent_at, held in echo:
            if vehicle == me:
                rtt = (received_at - echoed_sent_at - held) / self.speedup
                if self._plausible(rtt):
                    link.rtts.append(max(0.0, rtt))

    def echoes(self, now: float) -> tuple[tuple[int, float, float], ...]:
        """What our next state echoes: per peer, its last state's send time and how long we have held it."""
        return tuple((peer, l.last_state[0], max(0.0, now - l.last_state[1]))
                     for peer, l in sorted(self.peers.items()) if l.last_state is not None)

    def snapshot(self, now: float) -> dict[str, dict[str, float | int | None]]:
        """Per peer (keyed by its id as text, for JSON): delay p50/p99, round trip p50/p99 (ms), age of last word."""
        out: dict[str, dict[str, float | int | None]] = {}
        for peer, link in sorted(self.peers.items()):
            delays, rtts = list(link.delays), list(link.rtts)
            out[str(peer)] = {
                "heard": link.heard,
                "delay_ms_p50": round(percentile(delays, 0.5) * 1000, 2) if delays else None,
                "delay_ms_p99": round(percentile(delays, 0.99) * 1000, 2) if delays else None,
                "rtt_ms_p50": round(percentile(rtts, 0.5) * 1000, 2) if rtts else None,
                "rtt_ms_p99": round(percentile(rtts, 0.99) * 1000, 2) if rtts else None,
                "silent_s": round((now - link.last_heard) / self.speedup, 2) if link.last_heard is not None else None,
            }
        return out
