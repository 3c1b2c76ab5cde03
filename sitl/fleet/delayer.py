"""One-way link delay without ``sch_netem``: an NFQUEUE delayer run inside one network namespace.

The namespace's ``OUTPUT`` chain sends packets for delayed destinations to
NFQUEUE ``--queue``; this process holds each packet for the delay of its
destination address and then accepts it. Packets to one destination share one
delay, so they leave in the order they came (TCP sees latency, not
reordering). The delays live in a JSON file ``{"10.77.3.12": 50.0, ...}`` (ms),
re-read on SIGHUP, so a harness can change them while the fleet flies.

Started by :class:`sitl.fleet.netns.Netns` as
``ip netns exec NS python -m sitl.fleet.delayer --config FILE``; it prints ``ready``
once bound, and on SIGTERM releases every held packet and exits.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import select
import signal
import socket
import sys
import time
from pathlib import Path
from typing import Any

MAX_DELAY_MS = 10_000.0  # beyond this a "link" is a partition: use one
MAX_HELD = 50_000  # packets held at once; past that they go through undelayed (counted)


def load_delays(path: Path) -> dict[str, float]:
    """The ``{address: delay_ms}`` map of a config file, each delay checked to be within bounds."""
    raw = json.loads(path.read_text())
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: expected an object of address -> delay_ms")
    out: dict[str, float] = {}
    for addr, ms in raw.items():
        socket.inet_aton(addr)  # raises OSError on a malformed address
        if isinstance(ms, bool) or not isinstance(ms, (int, float)) or not math.isfinite(ms) \
                or not 0 <= ms <= MAX_DELAY_MS:
            raise ValueError(f"{path}: delay of {addr} must be 0..{MAX_DELAY_MS:g} ms, got {ms!r}")
        out[addr] = float(ms)
    return out


class Delayer:
    """Holds queued packets until their release time (the NFQUEUE side is passed in as callbacks)."""

    def __init__(self, delays: dict[str, float]) -> None:
        self.delays = delays
        self.held: list[tuple[float, int, Any]] = []  # (release at, seq, packet)
        self.seq = 0
        self.counters = {"queued": 0, "released": 0, "overflow": 0, "malformed": 0}

    def on_packet(self, pkt: Any) -> None:
        """NFQUEUE callback: hold ``pkt`` for the delay of its IPv4 destination."""
        header = pkt.get_payload()
        if len(header) < 20:
            self.counters["malformed"] += 1
            pkt.accept()
            return
        delay = self.delays.get(socket.inet_ntoa(header[16:20]), 0.0)
        if delay <= 0 or len(self.held) >= MAX_HELD:
            self.counters["overflow"] += int(delay > 0)
            pkt.accept()
            return
        self.seq += 1
        self.counters["queued"] += 1
        heapq.heappush(self.held, (time.monotonic() + delay / 1000.0, self.seq, pkt))

    def release_due(self, now: float) -> float | None:
        """Accept every packet whose time has come; seconds until the next one (None if none held)."""
        while self.held and self.held[0][0] <= now:
            _, _, pkt = heapq.heappop(self.held)
            pkt.accept()
            self.counters["released"] += 1
        return max(0.0, self.held[0][0] - now) if self.held else None

    def release_all(self) -> None:
        """Let every held packet go (on exit: a stopped delayer must not eat traffic)."""
        while self.held:
            heapq.heappop(self.held)[2].accept()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.fleet.delayer", description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, required=True, help="JSON file of address -> one-way delay (ms)")
    ap.add_argument("--queue", type=int, default=0, help="NFQUEUE number (default 0)")
    args = ap.parse_args(argv)
    try:
        from netfilterqueue import NetfilterQueue
    except ImportError:
        print("sitl.fleet.delayer: the NetfilterQueue package is missing (pip install NetfilterQueue)", file=sys.stderr)
        return 1
    try:
        delayer = Delayer(load_delays(args.config))
    except (OSError, ValueError) as e:
        print(f"sitl.fleet.delayer: bad config: {e}", file=sys.stderr)
        return 2
    stop = [False]

    def on_hup(*_: object) -> None:
        try:
            delayer.delays = load_delays(args.config)
        except (OSError, ValueError) as e:  # keep the delays we had: a half-written file must not unset them
            print(f"sitl.fleet.delayer: config not reloaded: {e}", file=sys.stderr, flush=True)

    def on_term(*_: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGHUP, on_hup)
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    nfq = NetfilterQueue()
    nfq.bind(args.queue, delayer.on_packet, max_len=20_000, range=20)  # the IPv4 header is all we read
    sock = socket.fromfd(nfq.get_fd(), socket.AF_NETLINK, socket.SOCK_RAW)
    print("ready", flush=True)
    try:
        timeout: float | None = None
        while not stop[0]:
            try:
                readable, _, _ = select.select([sock], [], [], 0.5 if timeout is None else min(timeout, 0.5))
            except InterruptedError:
                readable = []
            if readable:
                nfq.run(block=False)
            timeout = delayer.release_due(time.monotonic())
    finally:
        delayer.release_all()
        nfq.unbind()
        print("delayer " + " ".join(f"{k}={v}" for k, v in delayer.counters.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
