"""The Zenoh transport with real sessions on 127.0.0.1: handlers on the loop, queries, liveliness, fault isolation."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from pathlib import Path

import pytest

from agentd.testing import until
from agentd.transport import Keys, TransportError
from agentd.transport.zenoh_transport import ZenohTransport, config_value, make_config

K = Keys("ztest")
ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def mesh(n: int) -> list[ZenohTransport]:
    """``n`` peers on distinct ports; peer i connects to every peer before it."""
    ports = [free_port() for _ in range(n)]
    ts = []
    for i, port in enumerate(ports):
        ts.append(await ZenohTransport.open(listen=[f"tcp/127.0.0.1:{port}"],
                                            connect=[f"tcp/127.0.0.1:{p}" for p in ports[:i]]))
    await until(lambda: all(len(t.peers()) == n - 1 for t in ts), 5.0)
    return ts


async def propagated(src: ZenohTransport, dst: ZenohTransport) -> None:
    """Wait until ``src`` knows every declaration ``dst`` made so far (a peer's declarations arrive in order)."""
    got: list[bytes] = []
    probe = dst.subscribe("ztest/probe", lambda k, p: got.append(p))
    t0 = time.monotonic()
    while not got:
        assert time.monotonic() - t0 < 5.0, "declarations did not propagate"
        await src.publish("ztest/probe", b"?")
        await asyncio.sleep(0.02)
    probe.close()


async def close_all(ts):
    for t in ts:
        await t.close()


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


def test_config_defaults_and_file():
    cfg = make_config()
    assert config_value(cfg, "mode") == "peer"
    assert config_value(cfg, "scouting/multicast/enabled") is False
    assert config_value(cfg, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert config_value(cfg, "transport/link/tx/lease") == 1000
    assert config_value(cfg, "transport/shared_memory/enabled") is False
    cfg = make_config(ROOT / "deploy/zenoh/peer.json5", connect=["tcp/127.0.0.1:7999"])
    assert config_value(cfg, "mode") == "peer"
    assert config_value(cfg, "scouting/multicast/enabled") is False
    assert config_value(cfg, "transport/shared_memory/enabled") is False
    assert config_value(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7999"]
    with pytest.raises(TransportError):
        make_config(ROOT / "does-not-exist.json5")


def test_a_config_file_keeps_its_shared_memory_setting(tmp_path):
    own = tmp_path / "own.json5"
    own.write_text('{mode: "peer", transport: {shared_memory: {enabled: true}}}')
    assert config_value(make_config(own), "transport/shared_memory/enabled") is True


def test_pubsub_handlers_run_on_the_loop():
    async def main():
        a, b = await mesh(2)
        loop_thread = threading.current_thread()
        got = []

        def on_obs(key, payload):
            assert threading.current_thread() is loop_thread
            asyncio.get_running_loop()  # a handler may use the loop directly
            got.append((key, payload))

        b.subscribe(K.obs(), on_obs)
        await propagated(a, b)
        delivered = b.counters["delivered"]
        for i in range(20):
            await a.publish(K.obs(1), bytes([i]) * 1000)
        await until(lambda: len(got) == 20, 3.0)
        assert [p[0] for _, p in got] == list(range(20))  # in order
        assert {k for k, _ in got} == {K.obs(1)}
        assert b.counters["delivered"] - delivered == 20
        await close_all([a, b])
    run(main())


def test_handler_exceptions_do_not_break_delivery(caplog):
    async def main():
        a, b = await mesh(2)
        good = []

        def explode(key, payload):
            raise ValueError(f"cannot parse {payload!r}")

        b.subscribe(K.proposal(), explode)
        b.subscribe(K.proposal(), lambda k, p: good.append(p))
        await propagated(a, b)
        await a.publish(K.proposal(1), b"\xc1 garbage")
        await a.publish(K.proposal(1), b"fine")
        await until(lambda: len(good) == 2, 3.0)
        assert b.counters["handler_errors"] == 2
        await close_all([a, b])
    run(main())
    assert sum(getattr(r, "event", "") == "transport.handler_error" for r in caplog.records) == 2


def test_queryable_replies_are_computed_on_the_loop():
    async def main():
        a, b, c = await mesh(3)
        loop_thread = threading.current_thread()
        asked = []

        def status(i):
            def handler(key, payload):
                assert threading.current_thread() is loop_thread
                asked.append((i, key, payload))
                return f"status-{i}".encode()
            return handler

        a.queryable(K.status(1), status(1))
        b.queryable(K.status(2), status(2))
        c.queryable(K.status(3), lambda k, p: None)  # declines
        a.queryable(K.mission(), lambda k, p: b"mission-from-1")
        b.queryable(K.mission(), lambda k, p: 1 / 0)  # broken handler: counted, no reply
        await propagated(c, a)
        await propagated(c, b)
        t0 = time.monotonic()
        replies = await c.query(K.status(), timeout=1.0, payload=b"?")
        assert time.monotonic() - t0 < 0.9  # completes once every queryable is done, not at the timeout
        assert sorted(replies) == [(K.status(1), b"status-1"), (K.status(2), b"status-2")]
        assert sorted((i, p) for i, _, p in asked) == [(1, b"?"), (2, b"?")]
        assert await c.query(K.mission(), timeout=1.0) == [(K.mission(), b"mission-from-1")]
        assert b.counters["handler_errors"] == 1
        assert await c.query("uav/ztest/v/99/status", timeout=0.5) == []
        await close_all([a, b, c])
    run(main())


def test_liveliness_history_and_close_detection():
    async def main():
        a, b, c = await mesh(3)
        a.liveliness_token(K.alive(1))
        b.liveliness_token(K.alive(2))
        await asyncio.sleep(0.2)
        alive: set[str] = set()
        c.watch_liveliness(K.alive(), lambda k, up: (alive.add if up else alive.discard)(k))
        await until(lambda: alive == {K.alive(1), K.alive(2)}, 2.0)  # tokens present at subscribe time
        took = await (asyncio.gather(a.close(), until(lambda: K.alive(1) not in alive, 2.0)))
        assert took[1] < 2.0 and alive == {K.alive(2)}
        tok = c.liveliness_token(K.alive(3))
        await until(lambda: K.alive(3) in alive, 2.0)
        tok.close()
        await until(lambda: K.alive(3) not in alive, 2.0)
        await close_all([b, c])
    run(main())


def test_closed_transport_refuses_and_late_samples_are_ignored():
    async def main():
        a, b = await mesh(2)
        got = []
        sub = b.subscribe(K.state(), lambda k, p: got.append(p))
        await asyncio.sleep(0.2)
        sub.close()
        await a.publish(K.state(1), b"after-close")
        await asyncio.sleep(0.3)
        assert got == []
        await b.close()
        await b.close()  # idempotent
        with pytest.raises(TransportError):
            await b.publish(K.state(2), b"x")
        with pytest.raises(ValueError):
            await a.publish(K.state(), b"x")
        await a.close()
    run(main())


def test_a_burst_is_delivered_in_order_on_few_loop_wakeups():
    """Samples that arrive while the loop is busy wait in one queue: all delivered, in order, and the loop is
    woken once for the lot rather than once per sample (each wake-up is a self-pipe write and an epoll turn)."""
    async def main():
        a, b = await mesh(2)
        try:
            got = []
            b.subscribe(K.obs(), lambda k, p: got.append(p))
            await propagated(a, b)
            before, woken = b.counters["samples_in"], b.counters["loop_wakeups"]
            for i in range(100):
                await a.publish(K.obs(1), str(i).encode())
            t0 = time.monotonic()  # hold the loop while the burst reaches b's Zenoh threads
            while b.counters["samples_in"] - before < 100 and time.monotonic() - t0 < 5.0:
                time.sleep(0.01)
            arrived = b.counters["samples_in"] - before
            await until(lambda: len(got) == arrived, 3.0)
            assert arrived > 50, f"only {arrived} of 100 samples reached the subscriber"
            assert [int(p) for p in got] == sorted(int(p) for p in got)  # in publication order
            assert b.counters["loop_wakeups"] - woken <= 3, b.counters  # one for the burst (plus stragglers)
        finally:
            await close_all([a, b])
    run(main())


def test_without_loopback_a_transport_never_hears_its_own_publications():
    """The daemon opens its transport with ``loopback=False``: its own proposals, states and observations go to
    the peers only, not back through its own wildcard subscriptions (a callback and a decode per publish)."""
    async def main():
        a, b = await mesh(2)
        c = ZenohTransport(a.session, asyncio.get_running_loop(), loopback=False)  # a's session, without loopback
        try:
            mine, theirs = [], []
            a.subscribe(K.obs(), lambda k, p: mine.append(p))
            b.subscribe(K.obs(), lambda k, p: theirs.append(p))
            await propagated(a, b)
            await c.publish(K.obs(1), b"quiet")
            await a.publish(K.obs(1), b"echoed")
            await until(lambda: theirs == [b"quiet", b"echoed"], 3.0)
            await asyncio.sleep(0.2)
            assert mine == [b"echoed"]  # a hears its own loopback publication, not c's
        finally:
            await close_all([b, a])
    run(main())


def test_overflow_is_bounded_and_counted():
    async def main():
        a, b = await mesh(2)
        try:
            b.max_pending = 5
            got = []
            b.subscribe(K.obs(), lambda k, p: got.append(p))
            await propagated(a, b)
            before = b.counters["samples_in"]  # the probe that showed the subscription had propagated
            for i in range(200):  # publish without yielding: b's loop cannot drain meanwhile
                await a.publish(K.obs(1), b"x")
            # Block the loop while the samples reach b on Zenoh threads: all 200, or as many as Zenoh's own
            # congestion control let through the burst (it may drop some on a loaded machine), when no more come.
            t0 = last = time.monotonic()
            seen = 0
            while seen < 200 and time.monotonic() - last < 0.5 and time.monotonic() - t0 < 5.0:
                time.sleep(0.01)
                if b.counters["samples_in"] - before != seen:
                    seen, last = b.counters["samples_in"] - before, time.monotonic()
            assert seen > b.max_pending, f"only {seen} of 200 samples reached the subscriber"
            assert b._pending <= b.max_pending
            # every sample that arrived is delivered or counted dropped, none lost silently
            await until(lambda: len(got) + b.counters["overflow_dropped"] == b.counters["samples_in"] - before, 3.0)
            assert b.counters["overflow_dropped"] > 0 and len(got) >= b.max_pending
        finally:  # an open session's callback thread would keep the interpreter from exiting
            await close_all([a, b])
    run(main())
