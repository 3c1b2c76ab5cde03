"""The one module that owns the vehicle's UDP socket: a thin pump around ``Vehicle``.

Datagrams in: each is parsed on its own with a fresh pymavlink parser (a frame
never spans datagrams, so a garbage datagram costs exactly itself and cannot
desynchronise the next one), every decoded message goes to
``Vehicle.handle`` with the sender's address as the peer.

Datagrams out: a reply addressed to a peer goes to that peer only; a
broadcast goes to the configured outputs (the onboard/API port, optionally a
GCS port) and to every peer heard from recently (so ``udpout`` clients such as
MAVProxy get telemetry without configuration). Each destination has its own
encoder, hence its own MAVLink sequence numbers, as on a real multi-link
autopilot: a GCS computing packet loss from the sequence sees none.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

from pymavlink.dialects.v20 import common as mavlink

from agentd.clock import Clock
from sitl.vehicle.vehicle import Outgoing, Vehicle

log = logging.getLogger("sitl.udp")

Address = tuple[str, int]


class _Collector:
    """The ``file`` a pymavlink encoder writes to: keeps the last frame."""

    def __init__(self) -> None:
        self.frame = b""

    def write(self, data: bytes) -> None:
        self.frame = bytes(data)


class _Encoder:
    """MAVLink 2 frames for one destination (its own sequence numbers)."""

    def __init__(self, system: int, component: int) -> None:
        self._out = _Collector()
        self._mav = mavlink.MAVLink(self._out, srcSystem=system, srcComponent=component)

    def encode(self, msg: mavlink.MAVLink_message) -> bytes:
        self._mav.send(msg)
        return self._out.frame


@dataclass
class _Peer:
    encoder: _Encoder
    last_heard: float
    learned: bool  # False for the configured outputs, which never expire


class VehicleLink(asyncio.DatagramProtocol):
    """asyncio datagram protocol: feeds the vehicle and sends what it says."""

    def __init__(self, vehicle: Vehicle, clock: Clock, *, outputs: Sequence[Address] = (),
                 max_peers: int = 16, peer_timeout_s: float = 30.0) -> None:
        self.vehicle = vehicle
        self.clock = clock
        self.max_peers = max_peers
        self.peer_timeout_s = peer_timeout_s
        self.counters: Counter[str] = Counter()
        self._transport: asyncio.DatagramTransport | None = None
        self._peers: dict[Address, _Peer] = {}
        for addr in outputs:
            self._peers[addr] = _Peer(self._new_encoder(), 0.0, learned=False)

    def _new_encoder(self) -> _Encoder:
        return _Encoder(self.vehicle.config.system_id, self.vehicle.config.component_id)

    # -- asyncio callbacks -------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]  # the selector transport is duck-typed

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.counters["rx_datagrams"] += 1
        parser = mavlink.MAVLink(None, srcSystem=self.vehicle.config.system_id,
                                 srcComponent=self.vehicle.config.component_id)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception as exc:  # pymavlink raises assorted errors on hostile bytes; never let one kill us
            self.counters["rx_undecodable"] += 1
            log.debug("udp.undecodable peer=%s error=%s", addr, exc)
            return
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        self.counters["rx_bad_frames"] += len(msgs) - len(good)
        if len(parser.buf) > parser.buf_index:
            self.counters["rx_truncated"] += 1  # leftover bytes of a frame that never completed
        if not good:
            return
        self._learn(addr)
        now = self.clock.now()
        for msg in good:
            self.counters["rx_messages"] += 1
            self._send(self.vehicle.handle(msg, addr, now))

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable from an output nobody listens on yet: expected, not fatal.
        self.counters["tx_errors"] += 1
        log.debug("udp.error error=%s", exc)

    # -- driving -----------------------------------------------------------------------

    def tick(self) -> None:
        """Advance the vehicle to the clock's now and send what is due."""
        self._expire()
        self._send(self.vehicle.tick(self.clock.now()))

    def _learn(self, addr: Address) -> None:
        loop_now = asyncio.get_running_loop().time()
        peer = self._peers.get(addr)
        if peer is not None:
            peer.last_heard = loop_now
            return
        learned = sum(p.learned for p in self._peers.values())
        if learned >= self.max_peers:
            self.counters["peers_refused"] += 1
            return
        self._peers[addr] = _Peer(self._new_encoder(), loop_now, learned=True)
        log.info("udp.peer_learned vehicle=%d peer=%s:%d", self.vehicle.config.system_id, *addr)

    def _expire(self) -> None:
        loop_now = asyncio.get_running_loop().time()
        for addr in [a for a, p in self._peers.items() if p.learned and loop_now - p.last_heard > self.peer_timeout_s]:
            del self._peers[addr]
            log.info("udp.peer_expired vehicle=%d peer=%s:%d", self.vehicle.config.system_id, *addr)

    def _send(self, outgoing: list[Outgoing]) -> None:
        if self._transport is None:
            return
        for msg, dest in outgoing:
            targets = list(self._peers) if dest is None else [cast(Address, dest)]
            for addr in targets:
                peer = self._peers.get(addr)
                if peer is None:  # a reply to a peer we refused to learn: answer it anyway
                    peer = _Peer(self._new_encoder(), 0.0, learned=True)
                self._transport.sendto(peer.encoder.encode(msg), addr)
                self.counters["tx_messages"] += 1


async def run_vehicle(vehicle: Vehicle, clock: Clock, *, bind: Address, outputs: Sequence[Address] = (),
                      tick_hz: float = 20.0, stop: asyncio.Event | None = None,
                      ready: asyncio.Event | None = None) -> VehicleLink:
    """Serve ``vehicle`` on UDP ``bind`` until ``stop`` is set; the link (with its counters) at the end."""
    if not tick_hz > 0:
        raise ValueError(f"tick rate must be > 0, got {tick_hz}")
    loop = asyncio.get_running_loop()
    stop = stop or asyncio.Event()
    transport, link = await loop.create_datagram_endpoint(
        lambda: VehicleLink(vehicle, clock, outputs=outputs), local_addr=bind)
    period = 1.0 / tick_hz
    if ready is not None:
        ready.set()
    try:
        next_at = loop.time()
        while not stop.is_set():
            link.tick()
            next_at += period
            delay = next_at - loop.time()
            if delay < 0:  # we fell behind (a busy machine): skip ahead rather than burst
                next_at, delay = loop.time(), 0.0
            await asyncio.sleep(delay)  # stop is noticed within one tick
    finally:
        transport.close()
    return link
