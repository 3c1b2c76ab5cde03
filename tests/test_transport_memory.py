"""The in-memory transport and the key space: Zenoh-like semantics, fault hooks, handler isolation."""

from __future__ import annotations

import asyncio
import logging

import pytest

from agentd.testing import FakeClock, MemoryHub
from agentd.transport import Keys, TransportError, check_keyexpr, intersects

K = Keys("demo")


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 10))


async def settle(seconds: float = 0.0) -> None:
    await asyncio.sleep(seconds)
    for _ in range(5):
        await asyncio.sleep(0)


# --- key space ---

def test_key_builders_and_parse():
    assert K.alive(3) == "uav/demo/v/3/alive"
    assert K.proposal() == "uav/demo/v/*/proposal"
    assert K.mission() == "uav/demo/gcs/mission"
    assert K.cmd("all") == "uav/demo/gcs/cmd/all" and K.cmd(2) == "uav/demo/gcs/cmd/2"
    assert K.parse("uav/demo/v/12/obs").vehicle == 12
    assert K.parse("uav/demo/gcs/cmd/all").target == "all"
    assert K.parse("uav/demo/gcs/mission").kind == "mission"
    for foreign in ("uav/other/v/1/obs", "uav/demo/v/x/obs", "uav/demo/v/1/nope", "uav/demo/gcs/cmd/x"):
        assert K.parse(foreign) is None
    for bad in ("", "a/b c/../x?", "bad/fleet"):
        with pytest.raises(ValueError):
            Keys(bad)
    with pytest.raises(ValueError):
        K.state(-1)


@pytest.mark.parametrize("a, b, expected", [
    ("uav/f/v/*/obs", "uav/f/v/1/obs", True),
    ("uav/f/v/*/obs", "uav/f/v/1/state", False),
    ("uav/f/**", "uav/f/v/1/obs", True),
    ("uav/f/**", "uav/f", True),
    ("uav/**/obs", "uav/f/v/1/obs", True),
    ("uav/*/obs", "uav/f/v/1/obs", False),
    ("uav/f/v/*/alive", "uav/f/v/**", True),
    ("a/*", "a", False),
])
def test_intersects(a, b, expected):
    assert intersects(a, b) is expected and intersects(b, a) is expected


@pytest.mark.parametrize("bad", ["", "/a", "a/", "a//b", "a/b*", "a?b", "a/#"])
def test_check_keyexpr(bad):
    with pytest.raises(ValueError):
        check_keyexpr(bad)


# --- pub/sub ---

def test_publish_reaches_every_matching_subscriber_including_self():
    async def main():
        hub = MemoryHub()
        a, b = hub.transport(1), hub.transport(2)
        got = []
        b.subscribe(K.obs(), lambda k, p: got.append(("b", k, p)))
        a.subscribe(K.obs(), lambda k, p: got.append(("a", k, p)))
        b.subscribe(K.state(), lambda k, p: got.append(("wrong", k, p)))
        await a.publish(K.obs(1), b"x")
        assert got == []  # never inline: handlers run from the loop
        await settle()
        assert sorted(got) == [("a", K.obs(1), b"x"), ("b", K.obs(1), b"x")]
        assert a.counters["published"] == 1 and b.counters["delivered"] == 1
    run(main())


def test_order_is_kept_and_closed_subscriptions_stop():
    async def main():
        hub = MemoryHub()
        a, b = hub.transport(1), hub.transport(2)
        got = []
        sub = b.subscribe(K.obs(1), lambda k, p: got.append(p))
        for i in range(10):
            await a.publish(K.obs(1), bytes([i]))
        await settle()
        assert got == [bytes([i]) for i in range(10)]
        sub.close()
        sub.close()  # idempotent
        await a.publish(K.obs(1), b"late")
        await settle()
        assert len(got) == 10
    run(main())


def test_handler_exceptions_are_caught_logged_and_counted(caplog):
    async def main():
        hub = MemoryHub()
        a, b = hub.transport(1), hub.transport(2)
        got = []

        def bad(key, payload):
            raise ValueError("malformed payload")

        b.subscribe(K.obs(), bad)
        b.subscribe(K.obs(), lambda k, p: got.append(p))
        await a.publish(K.obs(1), b"\xff")
        await settle()
        assert got == [b"\xff"]  # the other handler still ran
        assert b.counters["handler_errors"] == 1
    with caplog.at_level(logging.WARNING, logger="agentd.transport"):
        run(main())
    assert any(getattr(r, "event", "") == "transport.handler_error" for r in caplog.records)


def test_drop_and_delay_hooks_reorder_and_lose():
    async def main():
        delays = {b"first": 0.05, b"second": 0.0}
        hub = MemoryHub(drop=lambda s, r, k: r == 3, delay=lambda s, r, k: 0.0)
        a, b, c = hub.transport(1), hub.transport(2), hub.transport(3)
        got_b, got_c = [], []
        b.subscribe(K.proposal(), lambda k, p: got_b.append(p))
        c.subscribe(K.proposal(), lambda k, p: got_c.append(p))
        current = {}
        hub.delay = lambda s, r, k: delays[current["p"]]
        for p in (b"first", b"second"):
            current["p"] = p
            await a.publish(K.proposal(1), p)
        await settle(0.1)
        assert got_b == [b"second", b"first"] and got_c == []
        assert hub.dropped == 2
    run(main())


def test_publish_after_close_and_bad_keys_raise():
    async def main():
        hub = MemoryHub()
        a = hub.transport(1)
        with pytest.raises(ValueError):
            await a.publish(K.obs(), b"x")  # wildcard
        with pytest.raises(ValueError):
            a.subscribe("a//b", lambda k, p: None)
        await a.close()
        with pytest.raises(TransportError):
            await a.publish(K.obs(1), b"x")
        hub.transport(1)  # the name is free again once closed
        with pytest.raises(ValueError):
            hub.transport(1)
    run(main())


# --- queries ---

def test_query_collects_replies_from_all_matching_queryables():
    async def main():
        hub = MemoryHub()
        t = {i: hub.transport(i) for i in (1, 2, 3)}
        seen = []
        for i in (1, 2):
            t[i].queryable(K.status(i), lambda k, p, i=i: seen.append(p) or f"s{i}".encode())
        t[3].queryable(K.status(3), lambda k, p: None)  # declines to answer
        t[1].queryable(K.mission(), lambda k, p: b"m1")
        t[2].queryable(K.mission(), lambda k, p: b"m2")
        replies = await t[3].query(K.status(), timeout=0.5, payload=b"q")
        assert sorted(replies) == [(K.status(1), b"s1"), (K.status(2), b"s2")]
        assert seen == [b"q", b"q"]
        assert sorted(p for _, p in await t[3].query(K.mission(), timeout=0.5)) == [b"m1", b"m2"]
        assert await t[3].query("uav/demo/v/9/status", timeout=0.1) == []
        with pytest.raises(ValueError):
            await t[3].query(K.status(), timeout=0)
    run(main())


def test_query_honours_timeout_drops_and_failing_queryables():
    async def main():
        hub = MemoryHub(delay=lambda s, r, k: 0.2 if 2 in (s, r) else 0.0)
        t = {i: hub.transport(i) for i in (1, 2, 3, 4)}
        t[1].queryable(K.status(1), lambda k, p: b"fast")
        t[2].queryable(K.status(2), lambda k, p: b"slow")
        t[3].queryable(K.status(3), lambda k, p: 1 / 0)
        replies = await t[4].query(K.status(), timeout=0.1)
        assert replies == [(K.status(1), b"fast")]
        assert t[3].counters["handler_errors"] == 1
        hub.disconnect(4, 1)
        assert await t[4].query(K.status(), timeout=0.1) == []
    run(main())


# --- liveliness ---

def test_liveliness_history_appear_and_disappear():
    async def main():
        hub = MemoryHub()
        a, b = hub.transport(1), hub.transport(2)
        tok = a.liveliness_token(K.alive(1))
        events = []
        b.watch_liveliness(K.alive(), lambda k, alive: events.append((k, alive)))
        await settle()
        assert events == [(K.alive(1), True)]  # tokens alive at subscribe time are reported
        b.liveliness_token(K.alive(2))
        await settle()
        assert events[-1] == (K.alive(2), True)  # own tokens too, as Zenoh does
        tok.close()
        await settle()
        assert events[-1] == (K.alive(1), False)
        a.liveliness_token(K.alive(1))
        await settle()
        await a.close()  # a closing transport withdraws its tokens
        await settle()
        assert events[-2:] == [(K.alive(1), True), (K.alive(1), False)]
    run(main())


def test_partition_and_heal_look_like_lease_expiry():
    async def main():
        hub = MemoryHub()
        t = {i: hub.transport(i) for i in (1, 2, 3, 4)}
        seen = {i: set() for i in t}
        for i, tr in t.items():
            tr.liveliness_token(K.alive(i))

            def on_alive(key, alive, i=i):
                (seen[i].add if alive else seen[i].discard)(K.parse(key).vehicle)

            tr.watch_liveliness(K.alive(), on_alive)
        await settle()
        assert all(s == {1, 2, 3, 4} for s in seen.values())
        got = []
        t[3].subscribe(K.obs(), lambda k, p: got.append(k))
        hub.partition({1, 2}, {3, 4})
        await settle()
        assert seen[1] == seen[2] == {1, 2} and seen[3] == seen[4] == {3, 4}
        await t[1].publish(K.obs(1), b"x")
        await t[4].publish(K.obs(4), b"y")
        await settle()
        assert got == [K.obs(4)]
        hub.heal()
        await settle()
        assert all(s == {1, 2, 3, 4} for s in seen.values())
    run(main())


def test_fake_clock_is_reexported():
    clock = FakeClock(start=10.0)
    clock.advance(2.5)
    assert clock.now() == 12.5
