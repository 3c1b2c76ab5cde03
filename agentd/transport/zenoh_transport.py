"""The Eclipse Zenoh transport: a thin pump between Zenoh's threads and the asyncio loop.

Theory of operation. Zenoh calls our callbacks on its own threads. A callback
does the least it can: copy the key and payload out of the Zenoh objects, then
hand them to the loop with ``loop.call_soon_threadsafe``; it never blocks, never
calls Zenoh and never runs daemon code. Handlers then run on the loop.

Queryables: the Zenoh callback hands the ``Query`` object itself to the loop;
the loop computes the reply, calls ``query.reply`` and then ``query.drop()``
(which tells the querier this queryable is done). The Zenoh thread never waits
for the loop. Queries use a callback whose *drop* hook fires when Zenoh
finishes the query (all replies in, or timeout), which resolves a future on the
loop: ``await query(...)`` never blocks the loop either.

Arrivals wait in one queue that the loop drains in order; only the first
arrival of a burst wakes the loop (one self-pipe write for a whole epoch's
proposals). If the loop falls behind, at most ``max_pending`` samples wait for
it; the rest are dropped and counted (``overflow_dropped``) rather than queued
without bound.

While a subscriber handler runs, ``received_at`` holds the ``time.monotonic()``
at which Zenoh's thread had its sample (``None`` otherwise): the daemon's epoch
trace reads it to time the thread -> loop hand-off.

Configuration: peer mode, no router, multicast scouting and gossip off unless a
config file turns them on, and endpoints from the file or from arguments (see
:func:`make_config` and deploy/zenoh/).

Why shared memory is off: Zenoh (1.x) sends a payload above 3 kB to a peer on
the same host through a 16 MB shared-memory pool, created on first use, and the
receiver maps the sender's pool. A vehicle's peers are on other computers, so
in the field this never applies; on one machine (the demo, the tests, the
benches) it cost each daemon its own 16 MB pool plus 16 MB per peer pool it
received from (a status reply or a mission is enough), and three threads.
Measured: a session sending 5 kB messages to 15 local peers had 65 MB of RSS
instead of 37; one receiving them from 15 peers 286 MB (their pools) instead
of 37.

Why gossip is off and each pair of peers must be dialed from one side only:
when both ends of a pair dial each other (two ``--connect``s, or gossip's
autoconnect racing an explicit connect) Zenoh puts both TCP links into one
transport; at a cut the lease expires on one of them and the transport lives on
through the other until that one dies too, which took ~10 s. A peer across a
cut then stayed "alive" that long although the lease is 1 s. With one link per
pair it is dropped after one lease (measured in namespaces: 0.8-1.1 s), and a
short connect retry period (100-250 ms) lets the dialing side re-link within a fraction of a second
of a heal.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import threading
import time
from collections import deque
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import Any

import zenoh

from agentd.transport.base import (Declaration, LivelinessHandler, QueryHandler, SampleHandler, TransportError,
                                   new_counters, run_handler)
from agentd.transport.keys import check_keyexpr, is_concrete

log = logging.getLogger("agentd.transport")

DEFAULT_LEASE_MS = 1000  # a silent peer's tokens vanish within about a lease
# Re-dial soon: only one side of each pair dials, so a peer that came up after its dialer, or a heal, waits
# for this retry before the two see each other (and until then each may commit as if the other did not exist).
RETRY_MS = {"period_init_ms": 100, "period_max_ms": 250, "period_increase_factor": 1.5}
MAX_PUBLISHERS = 64
DRAIN_BATCH = 64  # arrivals run per loop turn (then the loop's other callbacks get theirs)


def make_config(config_file: str | os.PathLike[str] | None = None, *, listen: Sequence[str] = (),
                connect: Sequence[str] = (), lease_ms: int | None = None,
                acl_file: str | os.PathLike[str] | None = None) -> zenoh.Config:
    """A Zenoh config: the file (if any), then our defaults for what it leaves unset, then the arguments.

    Defaults: ``mode: "peer"``, ``scouting/multicast/enabled: false``, ``scouting/gossip/enabled: false``
    (one link per pair of peers: see the module docstring), a connect retry of at most 250 ms and, without a
    file, listening on ``tcp/127.0.0.1:0`` with a lease of :data:`DEFAULT_LEASE_MS` and
    ``transport/shared_memory/enabled: false`` (see the module docstring; Zenoh cannot tell a file's explicit
    value of those two from its own default, so a file keeps what it says, deploy/zenoh/ sets both).
    ``listen``/``connect`` replace the file's endpoints when given. ``acl_file`` holds an
    ``access_control`` block (see :mod:`agentd.transport.acl`) that replaces the file's.
    """
    try:
        config = zenoh.Config.from_file(os.fspath(config_file)) if config_file is not None else zenoh.Config()
        if config_value(config, "mode") is None:
            config.insert_json5("mode", '"peer"')
        if config_value(config, "scouting/multicast/enabled") is None:
            config.insert_json5("scouting/multicast/enabled", "false")
        if config_value(config, "scouting/gossip/enabled") is None:
            config.insert_json5("scouting/gossip/enabled", "false")
        if config_value(config, "connect/retry") is None:
            config.insert_json5("connect/retry", json.dumps(RETRY_MS))
        if config_file is None:
            config.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
            config.insert_json5("transport/shared_memory/enabled", "false")
            lease_ms = DEFAULT_LEASE_MS if lease_ms is None else lease_ms
        if listen:
            config.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(list(connect)))
        if lease_ms is not None:
            config.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
        if acl_file is not None:
            config.insert_json5("access_control", Path(acl_file).read_text())
    except OSError as e:
        raise TransportError(f"cannot read {e.filename}: {e.strerror}") from None
    except zenoh.ZError as e:
        raise TransportError(f"bad Zenoh configuration ({config_file or 'defaults'}): {e}") from None
    return config


def config_value(config: zenoh.Config, path: str) -> Any:
    """One setting of a Zenoh config as a Python value (``None`` when unset)."""
    return json.loads(config.get_json(path))


class ZenohTransport:
    """:class:`agentd.transport.base.Transport` over one Zenoh session."""

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop, *, max_pending: int = 10_000,
                 loopback: bool = True) -> None:
        self.session = session
        # False: what we publish goes to remote subscribers only, never back to our own session's (the daemon
        # drops its own messages anyway; delivering them cost a callback, a hand-off and a decode per publish)
        self.loopback = loopback
        self.loop = loop
        self.closed = False
        self.counters = new_counters()
        self.max_pending = max_pending
        self._pending = 0
        self._queue: deque[tuple[Callable[..., None], tuple[Any, ...]]] = deque()  # arrivals for the loop
        self._draining = False  # a _drain is scheduled on the loop (the next arrival need not wake it)
        self._lock = threading.Lock()  # guards _pending, _queue and _draining between Zenoh threads and the loop
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._decls: list[Declaration] = []
        # time.monotonic() at which Zenoh's thread received the sample a subscriber handler is running for (None
        # outside a handler): lets the daemon trace the thread -> loop hand-off without a new handler signature
        self.received_at: float | None = None

    @classmethod
    async def open(cls, config: zenoh.Config | None = None, *, loopback: bool = True,
                   **config_args: Any) -> ZenohTransport:
        """Open a session (in a worker thread: Zenoh may wait for endpoints) bound to the running loop.

        ``loopback=False``: our publications skip our own subscribers (``__init__``).
        """
        loop = asyncio.get_running_loop()
        cfg = config if config is not None else make_config(**config_args)
        try:
            session = await asyncio.to_thread(zenoh.open, cfg)
        except zenoh.ZError as e:
            raise TransportError(f"cannot open a Zenoh session: {e}") from None
        return cls(session, loop, loopback=loopback)

    # --- from Zenoh threads to the loop ---

    def _post(self, fn: Callable[..., None], *args: Any, tally: str | None = None) -> bool:
        """Queue ``fn(*args)`` for the loop (called on a Zenoh thread); False if it could not be.

        Arrivals wait in one queue, and only the first of a burst wakes the loop (``call_soon_threadsafe``
        writes the loop's self-pipe: a system call, an ``epoll`` wake-up and a read each). The 15 proposals
        of a 16-vehicle epoch arrive within a millisecond: they cost one wake-up, not 15.

        ``tally``: a counter to count this arrival in, under the same lock (Zenoh calls back on several threads).
        """
        with self._lock:
            if tally is not None:
                self.counters[tally] += 1
            if self._pending >= self.max_pending:
                self.counters["overflow_dropped"] += 1
                return False
            self._pending += 1
            self._queue.append((fn, args))
            if self._draining:
                return True
            self._draining = True
            self.counters["loop_wakeups"] += 1
        try:
            self.loop.call_soon_threadsafe(self._drain)
            return True
        except RuntimeError:  # the loop is closed: we are shutting down
            with self._lock:
                self._queue.clear()
                self._pending = 0
                self._draining = False
            return False

    def _drain(self) -> None:
        """On the loop: run what the Zenoh threads queued, in arrival order, at most DRAIN_BATCH per turn.

        The loop's other callbacks (timers, the negotiation resuming) get their turn between batches.
        """
        with self._lock:
            batch = [self._queue.popleft() for _ in range(min(DRAIN_BATCH, len(self._queue)))]
            self._pending -= len(batch)
        for fn, args in batch:
            if self.closed:
                continue
            try:
                fn(*args)
            except Exception:  # noqa: BLE001 - the handlers count their own errors; nothing may stop the queue
                log.exception("transport.callback_failed callback=%s", getattr(fn, "__qualname__", fn))
        with self._lock:
            if not self._queue:
                self._draining = False
                return
        self.loop.call_soon(self._drain)

    def _declared(self, kind: str, keyexpr: str, entity: Any) -> Declaration:
        decl = Declaration(kind, keyexpr, entity.undeclare)
        self._decls.append(decl)
        return decl

    @property
    def _destination(self) -> zenoh.Locality:
        return zenoh.Locality.ANY if self.loopback else zenoh.Locality.REMOTE

    # --- the Transport interface ---

    def _check_open(self) -> None:
        if self.closed:
            raise TransportError("the Zenoh transport is closed")

    async def publish(self, key: str, payload: bytes) -> None:
        self._check_open()
        if not is_concrete(check_keyexpr(key)):
            raise ValueError(f"cannot publish on a wildcard key expression {key!r}")
        try:
            pub = self._publishers.get(key)
            if pub is None and len(self._publishers) < MAX_PUBLISHERS:
                pub = self._publishers[key] = self.session.declare_publisher(key, express=True,
                                                                             allowed_destination=self._destination)
            if pub is not None:
                pub.put(bytes(payload))
            else:
                self.session.put(key, bytes(payload), express=True, allowed_destination=self._destination)
        except zenoh.ZError as e:
            raise TransportError(f"publish on {key} failed: {e}") from None
        self.counters["published"] += 1

    def subscribe(self, keyexpr: str, handler: SampleHandler) -> Declaration:
        self._check_open()
        check_keyexpr(keyexpr)
        decl: Declaration

        def deliver(key: str, payload: bytes, received: float) -> None:
            if not decl.closed:
                self.counters["delivered"] += 1
                self.received_at = received
                try:
                    run_handler(self.counters, "subscriber", key, handler, key, payload)
                finally:
                    self.received_at = None

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            if sample.kind == zenoh.SampleKind.PUT:
                self._post(deliver, str(sample.key_expr), sample.payload.to_bytes(), time.monotonic(),
                           tally="samples_in")  # = delivered + overflow_dropped + pending + closed

        sub = self._zcall(lambda: self.session.declare_subscriber(keyexpr, zenoh.handlers.Callback(on_sample)))
        decl = self._declared("subscriber", keyexpr, sub)
        return decl

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Declaration:
        self._check_open()
        check_keyexpr(keyexpr)
        decl: Declaration

        def answer(query: zenoh.Query, key: str, payload: bytes | None) -> None:
            try:
                if decl.closed:
                    return
                reply = run_handler(self.counters, "queryable", key, handler, key, payload)
                if reply is None:
                    return
                if not isinstance(reply, (bytes, bytearray)):
                    self.counters["reply_errors"] += 1
                    log.warning("transport.bad_reply key=%s type=%s", key, type(reply).__name__)
                    return
                query.reply(keyexpr if is_concrete(keyexpr) else key, bytes(reply))
                self.counters["queries_served"] += 1
            except zenoh.ZError as e:  # the querier gave up, or the session is closing
                self.counters["reply_errors"] += 1
                log.info("transport.reply_failed key=%s error=%s", key, e)
            finally:
                query.drop()  # type: ignore[no-untyped-call]

        def on_query(query: zenoh.Query) -> None:  # Zenoh thread
            payload = query.payload.to_bytes() if query.payload is not None else None
            if not self._post(answer, query, str(query.key_expr), payload):
                query.drop()  # type: ignore[no-untyped-call]

        q = self._zcall(lambda: self.session.declare_queryable(keyexpr, zenoh.handlers.Callback(on_query)))
        decl = self._declared("queryable", keyexpr, q)
        return decl

    async def query(self, selector: str, *, timeout: float, payload: bytes | None = None) -> list[tuple[str, bytes]]:
        self._check_open()
        if not timeout > 0:
            raise ValueError(f"query timeout must be > 0, got {timeout}")
        check_keyexpr(selector.split("?", 1)[0])
        replies: list[tuple[str, bytes]] = []
        errors = [0]
        done = self.loop.create_future()

        def on_reply(reply: zenoh.Reply) -> None:  # Zenoh thread; list.append is atomic
            ok = reply.ok
            if ok is None:
                errors[0] += 1
            else:
                replies.append((str(ok.key_expr), ok.payload.to_bytes()))

        def finish() -> None:
            if not done.done():
                done.set_result(None)

        def on_done() -> None:  # Zenoh thread, once the query is over
            try:
                self.loop.call_soon_threadsafe(finish)
            except RuntimeError:
                pass

        self.counters["queries_sent"] += 1
        self._zcall(lambda: self.session.get(
            selector, zenoh.handlers.Callback(on_reply, on_done), timeout=timeout, payload=payload,
            target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE))
        try:
            await asyncio.wait_for(done, timeout + 1.0)  # Zenoh ends it at `timeout`; this is a safety net
        except TimeoutError:
            log.warning("transport.query_stuck selector=%s", selector)
        self.counters["replies_received"] += len(replies)
        self.counters["reply_errors"] += errors[0]
        return list(replies)

    def liveliness_token(self, key: str) -> Declaration:
        self._check_open()
        if not is_concrete(check_keyexpr(key)):
            raise ValueError(f"a liveliness token needs a concrete key, got {key!r}")
        token = self._zcall(lambda: self.session.liveliness().declare_token(key))
        return self._declared("token", key, token)

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> Declaration:
        self._check_open()
        check_keyexpr(keyexpr)
        decl: Declaration

        def notify(key: str, alive: bool) -> None:
            log.info("liveliness.%s key=%s", "up" if alive else "down", key)  # what the lease decided, and when
            if not decl.closed:
                run_handler(self.counters, "liveliness", key, handler, key, alive)

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh thread
            self._post(notify, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self._zcall(lambda: self.session.liveliness().declare_subscriber(
            keyexpr, zenoh.handlers.Callback(on_sample), history=True))
        decl = self._declared("liveliness_watcher", keyexpr, sub)
        return decl

    async def close(self) -> None:
        """Undeclare everything and close the session (peers see our tokens go at once)."""
        if self.closed:
            return
        self.closed = True
        for decl in reversed(self._decls):
            decl.close()
        self._decls.clear()
        for pub in self._publishers.values():
            try:
                pub.undeclare()  # type: ignore[no-untyped-call]
            except zenoh.ZError:
                pass
        self._publishers.clear()
        try:
            await asyncio.to_thread(self.session.close)
        except zenoh.ZError as e:
            log.info("transport.close_failed error=%s", e)

    # --- helpers ---

    def _zcall(self, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except zenoh.ZError as e:
            raise TransportError(str(e)) from None

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is connected to (for diagnostics and tests)."""
        return [str(z) for z in self.session.info.peers_zid()]
