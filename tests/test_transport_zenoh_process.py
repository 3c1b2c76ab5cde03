"""Zenoh across real processes on 127.0.0.1: delivery, queries, and failure detection of a killed or frozen peer."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time

from agentd.testing import until
from agentd.transport import Keys
from agentd.transport.zenoh_transport import ZenohTransport

K = Keys("zproc")

# A peer process: a liveliness token, an echo of proposals onto its obs key, a status queryable.
# It lives at most 30 s whatever happens to the test.
CHILD = r"""
import asyncio, sys
from agentd.transport import Keys
from agentd.transport.zenoh_transport import ZenohTransport

async def main(vid, listen, connect):
    K = Keys("zproc")
    t = await ZenohTransport.open(listen=[listen], connect=[connect])
    t.liveliness_token(K.alive(vid))
    t.subscribe(K.proposal(0), lambda k, p: asyncio.ensure_future(t.publish(K.obs(vid), p)))
    t.queryable(K.status(vid), lambda k, p: b"status-%d" % vid)
    print("ready", flush=True)
    await asyncio.sleep(30)

asyncio.run(main(int(sys.argv[1]), sys.argv[2], sys.argv[3]))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_peer_processes():
    async def main(children):
        port = free_port()
        me = await ZenohTransport.open(listen=[f"tcp/127.0.0.1:{port}"])
        alive: set[str] = set()
        me.watch_liveliness(K.alive(), lambda k, up: (alive.add if up else alive.discard)(k))
        for vid in (1, 2):
            children.append(subprocess.Popen(
                [sys.executable, "-c", CHILD, str(vid), f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{port}"],
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL))
        await until(lambda: alive == {K.alive(1), K.alive(2)}, 15.0)

        echoes: dict[tuple[str, bytes], float] = {}
        me.subscribe(K.obs(), lambda k, p: echoes.setdefault((k, p), time.perf_counter()))
        t0 = time.monotonic()
        while {k for k, _ in echoes} != {K.obs(1), K.obs(2)}:  # until both children know our subscription
            assert time.monotonic() - t0 < 10.0, "children never echoed"
            await me.publish(K.proposal(0), b"probe")
            await asyncio.sleep(0.05)
        await asyncio.sleep(0.2)  # let late probe echoes drain
        echoes.clear()
        sent = {}
        for i in range(30):
            payload = b"%04d" % i + b"x" * 1000
            sent[payload] = time.perf_counter()
            await me.publish(K.proposal(0), payload)
            await asyncio.sleep(0.005)
        await until(lambda: len(echoes) == 60, 5.0)  # every proposal echoed by both children
        rtt = sorted(t - sent[p] for (_, p), t in echoes.items())
        print(f"cross-process echo round trip: p50 {rtt[30] * 1e3:.2f} ms, max {rtt[-1] * 1e3:.2f} ms")

        replies = await me.query(K.status(), timeout=2.0)
        assert sorted(replies) == [(K.status(1), b"status-1"), (K.status(2), b"status-2")]

        children[0].kill()  # crash: the kernel closes its sockets
        t_kill = await until(lambda: K.alive(1) not in alive, 3.0)
        os.kill(children[1].pid, signal.SIGSTOP)  # frozen: silent, sockets open; only the lease can tell
        t_stop = await until(lambda: K.alive(2) not in alive, 4.0)
        print(f"liveliness lost after kill: {t_kill:.2f} s, after freeze: {t_stop:.2f} s")
        assert t_kill < 2.0 and t_stop < 3.0
        await me.close()

    children: list[subprocess.Popen] = []
    try:
        asyncio.run(asyncio.wait_for(main(children), 40))
    finally:
        for c in children:
            c.kill()
            c.wait(timeout=10)
