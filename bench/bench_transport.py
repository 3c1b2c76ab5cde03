"""Latency of the Zenoh transport on 127.0.0.1, and of an emulated DSA epoch; writes bench/results/transport.json.

Run: .venv/bin/python bench/bench_transport.py [--epochs 100] [--messages 500]

1. publish -> handler latency between two sessions in one process;
2. the same between two processes (one-way, both sides read CLOCK_MONOTONIC,
   which Linux shares between processes);
3. a DSA epoch as agentd runs it: 4 vehicles, each its own process and Zenoh
   peer, 3 rounds; in every round each vehicle publishes a ~1 KB Proposal
   (real wire codec) and waits for the other 3 proposals of the same
   (epoch, round), or the round timeout. Epochs start on a shared clock, as
   decision epochs do; an epoch's time runs from its scheduled start until the
   vehicle holds every proposal of the last round. This is the figure the
   issue bounds by 50 ms at p99.
Everything is real: sessions, sockets, msgpack, validation, asyncio hand-off.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from agentd.transport import Keys
from agentd.transport.zenoh_transport import ZenohTransport
from agentd.wire import Proposal, Visit, decode, encode

OUT = Path(__file__).resolve().parent / "results" / "transport.json"
K = Keys("bench")
ROUNDS = 3
VEHICLES = 4


def free_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def pct(values: list[float], q: float) -> float:
    v = sorted(values)
    return v[min(len(v) - 1, int(round(q * (len(v) - 1))))]


def summary_ms(values: list[float]) -> dict[str, Any]:
    ms = [x * 1e3 for x in values]
    return {"n": len(ms), "p50_ms": round(pct(ms, 0.50), 3), "p99_ms": round(pct(ms, 0.99), 3),
            "max_ms": round(max(ms), 3), "mean_ms": round(statistics.fmean(ms), 3)}


def proposal(vehicle: int, epoch: int, rnd: int) -> Proposal:
    """A proposal of about 1 KB: 70 visits."""
    visits = tuple(Visit(target=f"t{(vehicle * 7 + i) % 100}", eta=epoch * 10.0 + i * 1.25) for i in range(70))
    return Proposal(vehicle=vehicle, epoch=epoch, round=rnd, revision=1, committed=visits[0].target,
                    itinerary=visits, utility=0.5, sent_at=time.time())


async def open_peer(port: int, connect: list[int]) -> ZenohTransport:
    return await ZenohTransport.open(listen=[f"tcp/127.0.0.1:{port}"],
                                     connect=[f"tcp/127.0.0.1:{p}" for p in connect])


async def wait_alive(t: ZenohTransport, n: int, timeout: float = 15.0) -> None:
    alive: set[str] = set()
    t.watch_liveliness(K.alive(), lambda k, up: (alive.add if up else alive.discard)(k))
    deadline = time.monotonic() + timeout
    while len(alive) < n:
        if time.monotonic() > deadline:
            raise RuntimeError(f"only {len(alive)} of {n} peers alive after {timeout} s")
        await asyncio.sleep(0.02)


# --- 1 and 2: one-way latency ---

async def stream(sender: ZenohTransport, count: int) -> None:
    body = b"x" * 1000
    for i in range(count):
        await sender.publish(K.obs(1), b"%.9f|" % time.perf_counter() + body)
        await asyncio.sleep(0.002)


def receiver(lat: list[float]):
    def on(key: str, payload: bytes) -> None:
        lat.append(time.perf_counter() - float(payload.split(b"|", 1)[0]))
    return on


async def in_process(count: int) -> dict[str, Any]:
    pa, pb = free_ports(2)
    a = await open_peer(pa, [])
    b = await open_peer(pb, [pa])
    lat: list[float] = []
    b.subscribe(K.obs(1), receiver(lat))
    await asyncio.sleep(0.5)
    await stream(a, count)
    await asyncio.sleep(0.3)
    await a.close()
    await b.close()
    return summary_ms(lat)


async def child_sender(port: int, connect: int, count: int) -> None:
    t = await open_peer(port, [connect])
    t.liveliness_token(K.alive(1))
    await wait_alive(t, 2)
    await asyncio.sleep(0.5)
    await stream(t, count)
    await asyncio.sleep(0.5)
    await t.close()


async def two_process(count: int) -> dict[str, Any]:
    pa, pb = free_ports(2)
    me = await open_peer(pa, [])
    me.liveliness_token(K.alive(0))
    lat: list[float] = []
    me.subscribe(K.obs(1), receiver(lat))
    child = subprocess.Popen([sys.executable, __file__, "--child-sender", str(pb), str(pa), str(count)])
    try:
        while child.poll() is None:
            await asyncio.sleep(0.05)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait(timeout=10)
    await me.close()
    return summary_ms(lat)


# --- 3: the DSA epoch ---

async def child_dsa(vid: int, ports: list[int], t0: float, epochs: int, period: float, round_timeout: float) -> None:
    t = await open_peer(ports[vid - 1], ports[: vid - 1])
    t.liveliness_token(K.alive(vid))
    await wait_alive(t, VEHICLES)
    others = set(range(1, VEHICLES + 1)) - {vid}
    heard: dict[tuple[int, int], set[int]] = {}
    waiting: dict[tuple[int, int], asyncio.Event] = {}
    flight: dict[tuple[int, int], float] = {}  # in-flight time of the proposal that completed the round

    def on_proposal(key: str, payload: bytes) -> None:
        p = decode(payload)
        if p.vehicle == vid:
            return
        slot = (p.epoch, p.round)
        got = heard.setdefault(slot, set())
        got.add(p.vehicle)
        if got >= others:
            flight[slot] = (time.time() - p.sent_at) * 1e3
            if slot in waiting:
                waiting[slot].set()

    t.subscribe(K.proposal(), on_proposal)
    loop = asyncio.get_running_loop()
    results = []
    for epoch in range(epochs):
        start = t0 + epoch * period  # the shared clock: every vehicle agrees on the epoch start
        await asyncio.sleep(max(0.0, start - time.time()))
        timed_out = 0
        round_ms = []
        for rnd in range(ROUNDS):
            slot = (epoch, rnd)
            event = waiting[slot] = asyncio.Event()
            r0 = loop.time()
            await t.publish(K.proposal(vid), encode(proposal(vid, epoch, rnd)))
            if not heard.get(slot, set()) >= others:
                try:
                    await asyncio.wait_for(event.wait(), round_timeout)
                except TimeoutError:
                    timed_out += 1  # planned around: the round goes on without the missing proposals
            round_ms.append((loop.time() - r0) * 1e3)
            del waiting[slot]
        results.append({"epoch": epoch, "ms": (time.time() - start) * 1e3, "rounds_ms": round_ms,
                        "timed_out": timed_out, "last_flight_ms": [flight.get((epoch, r)) for r in range(ROUNDS)]})
        heard = {k: v for k, v in heard.items() if k[0] >= epoch}
    print(json.dumps({"vehicle": vid, "epochs": results}), flush=True)
    await asyncio.sleep(0.5)  # let the others finish their last round before our token goes
    await t.close()


def dsa_epoch(epochs: int, period: float, round_timeout: float, warmup: int) -> dict[str, Any]:
    ports = free_ports(VEHICLES)
    t0 = time.time() + 4.0  # time for the four peers to start and mesh
    procs = [subprocess.Popen([sys.executable, __file__, "--child-dsa", str(v), ",".join(map(str, ports)), repr(t0),
                               str(epochs), str(period), str(round_timeout)], stdout=subprocess.PIPE, text=True)
             for v in range(1, VEHICLES + 1)]
    outs = []
    try:
        for p in procs:
            out, _ = p.communicate(timeout=60 + epochs * period * 2)
            outs.append(json.loads(out.strip().splitlines()[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    epoch_s = [e["ms"] / 1e3 for o in outs for e in o["epochs"][warmup:]]
    round_s = [r / 1e3 for o in outs for e in o["epochs"][warmup:] for r in e["rounds_ms"]]
    timed_out = sum(e["timed_out"] for o in outs for e in o["epochs"][warmup:])
    flight_s = [f / 1e3 for o in outs for e in o["epochs"][warmup:] for f in e["last_flight_ms"] if f is not None]
    return {"vehicles": VEHICLES, "rounds": ROUNDS, "proposal_bytes": len(encode(proposal(1, 0, 0))),
            "epochs": epochs - warmup, "warmup_epochs": warmup, "epoch_period_s": period,
            "round_timeout_s": round_timeout, "epoch": summary_ms(epoch_s), "round": summary_ms(round_s),
            "last_proposal_in_flight": summary_ms(flight_s),
            "rounds_timed_out": timed_out, "rounds_total": len(round_s)}


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "--child-sender":
        asyncio.run(child_sender(int(args[1]), int(args[2]), int(args[3])))
        return 0
    if args and args[0] == "--child-dsa":
        vid, ports, t0, epochs, period, rt = args[1:7]
        asyncio.run(child_dsa(int(vid), [int(p) for p in ports.split(",")], float(t0), int(epochs), float(period),
                              float(rt)))
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--messages", type=int, default=500, help="messages per latency run")
    p.add_argument("--epochs", type=int, default=100, help="DSA epochs (after 5 warm-up epochs)")
    p.add_argument("--period", type=float, default=0.15, help="seconds between epoch starts")
    p.add_argument("--round-timeout", type=float, default=0.2, help="DSA round timeout, seconds")
    a = p.parse_args(args)
    from importlib.metadata import version

    result: dict[str, Any] = {"python": platform.python_version(), "machine": platform.machine(),
                              "eclipse_zenoh": version("eclipse-zenoh"), "cpus": _cpus(),
                              "load_average_at_start": [round(x, 2) for x in os.getloadavg()]}
    result["in_process"] = asyncio.run(in_process(a.messages))
    print(f"publish->handler, 2 sessions, 1 process : {_fmt(result['in_process'])}")
    result["two_processes"] = asyncio.run(two_process(a.messages))
    print(f"publish->handler, 2 processes          : {_fmt(result['two_processes'])}")
    result["dsa_epoch"] = dsa_epoch(a.epochs + 5, a.period, a.round_timeout, warmup=5)
    d = result["dsa_epoch"]
    print(f"DSA epoch, 4 processes x 3 rounds, {d['proposal_bytes']} B proposals: {_fmt(d['epoch'])}; "
          f"per round {_fmt(d['round'])}; rounds timed out {d['rounds_timed_out']}/{d['rounds_total']}")
    print(f"  the proposal that completed a round, sent_at -> handler: {_fmt(d['last_proposal_in_flight'])} "
          f"(4 busy processes on {result['cpus']} CPUs: mostly scheduling, not the wire)")
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {OUT.relative_to(OUT.parents[2])}")
    return 0


def _fmt(s: dict[str, Any]) -> str:
    return f"p50 {s['p50_ms']:.2f} ms, p99 {s['p99_ms']:.2f} ms, max {s['max_ms']:.2f} ms (n={s['n']})"


def _cpus() -> int:
    return len(os.sched_getaffinity(0))


if __name__ == "__main__":
    sys.exit(main())
