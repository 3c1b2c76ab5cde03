"""A linked in-memory transport for unit tests: same semantics as Zenoh, no sockets.

Theory of operation. A :class:`MemoryHub` links any number of
:class:`MemoryTransport` endpoints (one per vehicle, or ``"gcs"``) living on one
asyncio loop. Like a Zenoh session, an endpoint hears its own publications,
answers its own queries and sees its own liveliness tokens. Delivery is never
inline: every handler runs from the loop's queue, in order, after ``publish``
returns, so tests see the same interleavings as with the real network.

Faults, all per message and decided by the hub:
- ``drop(sender, receiver, key) -> bool``: the sample or reply is lost (counted in ``hub.dropped``);
- ``delay(sender, receiver, key) -> float``: loop seconds before delivery (varying
  delays reorder messages);
- ``disconnect(a, b)`` / ``partition(group, ...)`` / ``heal()``: cut links; each side
  sees the other's liveliness tokens disappear (and reappear on reconnect), as a
  Zenoh peer does when a lease expires.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Hashable, Iterable

from agentd.transport.base import (Declaration, LivelinessHandler, QueryHandler, SampleHandler, TransportError,
                                   new_counters, run_handler)
from agentd.transport.keys import check_keyexpr, intersects, is_concrete

Name = Hashable
DropRule = Callable[[Name, Name, str], bool]
DelayRule = Callable[[Name, Name, str], float]


class MemoryHub:
    """The shared medium linking in-memory transports; owns the fault hooks."""

    def __init__(self, *, drop: DropRule | None = None, delay: DelayRule | None = None) -> None:
        self.drop = drop
        self.delay = delay
        self.dropped = 0
        self._endpoints: dict[Name, MemoryTransport] = {}
        self._cut: set[frozenset[Name]] = set()

    def transport(self, name: Name) -> MemoryTransport:
        """A new endpoint named ``name`` (a vehicle id or e.g. ``"gcs"``) on the running loop."""
        old = self._endpoints.get(name)
        if old is not None and not old.closed:
            raise ValueError(f"an open transport named {name!r} already exists on this hub")
        t = MemoryTransport(self, name, asyncio.get_running_loop())
        self._endpoints[name] = t
        return t

    # --- links ---

    def linked(self, a: Name, b: Name) -> bool:
        return a == b or frozenset((a, b)) not in self._cut

    def disconnect(self, a: Name, b: Name) -> None:
        """Cut the link between ``a`` and ``b`` (both directions)."""
        if a == b or not self.linked(a, b):
            return
        self._cut.add(frozenset((a, b)))
        self._liveliness_link_changed(a, b, alive=False)

    def connect(self, a: Name, b: Name) -> None:
        """Restore the link between ``a`` and ``b``."""
        if self.linked(a, b):
            return
        self._cut.discard(frozenset((a, b)))
        self._liveliness_link_changed(a, b, alive=True)

    def partition(self, *groups: Iterable[Name]) -> None:
        """Cut every link between members of different groups (names not listed stay linked)."""
        sets = [set(g) for g in groups]
        for i, g in enumerate(sets):
            for h in sets[i + 1:]:
                for a in g:
                    for b in h:
                        self.disconnect(a, b)

    def heal(self) -> None:
        """Restore every cut link."""
        for pair in list(self._cut):
            a, b = tuple(pair)
            self.connect(a, b)

    # --- delivery ---

    def _peers(self, sender: Name) -> list[MemoryTransport]:
        return [t for t in self._endpoints.values() if not t.closed and self.linked(sender, t.name)]

    def _fate(self, sender: Name, receiver: Name, key: str) -> float | None:
        """Loop seconds until delivery, or None when the message is dropped."""
        if self.drop is not None and self.drop(sender, receiver, key):
            self.dropped += 1
            return None
        d = 0.0 if self.delay is None else float(self.delay(sender, receiver, key))
        return max(0.0, d)

    def _send(self, sender: Name, key: str, payload: bytes) -> None:
        for t in self._peers(sender):
            for sub in list(t._subs):
                if intersects(sub.keyexpr, key):
                    d = self._fate(sender, t.name, key)
                    if d is not None:
                        t._schedule(d, t._deliver, sub, key, payload)

    def _tokens_visible_to(self, watcher: MemoryTransport, keyexpr: str) -> list[str]:
        return [tok.keyexpr for t in self._peers(watcher.name) for tok in t._tokens if intersects(keyexpr, tok.keyexpr)]

    def _token_changed(self, owner: MemoryTransport, key: str, alive: bool) -> None:
        for t in self._peers(owner.name):
            t._notify_liveliness(key, alive)

    def _liveliness_link_changed(self, a: Name, b: Name, *, alive: bool) -> None:
        ta, tb = self._endpoints.get(a), self._endpoints.get(b)
        for watcher, owner in ((ta, tb), (tb, ta)):
            if watcher is None or owner is None or watcher.closed or owner.closed:
                continue
            for tok in owner._tokens:
                watcher._notify_liveliness(tok.keyexpr, alive)


class MemoryTransport:
    """One endpoint of a :class:`MemoryHub`; implements :class:`agentd.transport.base.Transport`."""

    def __init__(self, hub: MemoryHub, name: Name, loop: asyncio.AbstractEventLoop) -> None:
        self.hub = hub
        self.name = name
        self.loop = loop
        self.closed = False
        self.counters = new_counters()
        self._subs: list[Declaration] = []
        self._queryables: list[Declaration] = []
        self._tokens: list[Declaration] = []
        self._watchers: list[Declaration] = []
        self._handlers: dict[int, Callable[..., object]] = {}

    def _check_open(self) -> None:
        if self.closed:
            raise TransportError(f"transport {self.name!r} is closed")

    def _declare(self, kind: str, keyexpr: str, registry: list[Declaration], handler: Callable[..., object] | None,
                 on_close: Callable[[Declaration], None] | None = None) -> Declaration:
        self._check_open()
        check_keyexpr(keyexpr)
        decl: Declaration

        def undeclare() -> None:
            if decl in registry:
                registry.remove(decl)
            self._handlers.pop(id(decl), None)
            if on_close is not None:
                on_close(decl)

        decl = Declaration(kind, keyexpr, undeclare)
        if handler is not None:
            self._handlers[id(decl)] = handler
        registry.append(decl)
        return decl

    def _schedule(self, delay: float, fn: Callable[..., None], *args: object) -> None:
        if delay > 0:
            self.loop.call_later(delay, fn, *args)
        else:
            self.loop.call_soon(fn, *args)

    def _deliver(self, sub: Declaration, key: str, payload: bytes) -> None:
        handler = self._handlers.get(id(sub))
        if self.closed or sub.closed or handler is None:
            return
        self.counters["samples_in"] += 1  # no queue in memory: every sample that arrives is delivered
        self.counters["delivered"] += 1
        run_handler(self.counters, "subscriber", key, handler, key, payload)

    def _notify_liveliness(self, key: str, alive: bool) -> None:
        for w in list(self._watchers):
            if intersects(w.keyexpr, key):
                self._schedule(0.0, self._call_watcher, w, key, alive)

    def _call_watcher(self, w: Declaration, key: str, alive: bool) -> None:
        handler = self._handlers.get(id(w))
        if not self.closed and not w.closed and handler is not None:
            run_handler(self.counters, "liveliness", key, handler, key, alive)

    # --- the Transport interface ---

    async def publish(self, key: str, payload: bytes) -> None:
        self._check_open()
        check_keyexpr(key)
        if not is_concrete(key):
            raise ValueError(f"cannot publish on a wildcard key expression {key!r}")
        self.counters["published"] += 1
        self.hub._send(self.name, key, bytes(payload))

    def subscribe(self, keyexpr: str, handler: SampleHandler) -> Declaration:
        return self._declare("subscriber", keyexpr, self._subs, handler)

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Declaration:
        return self._declare("queryable", keyexpr, self._queryables, handler)

    async def query(self, selector: str, *, timeout: float, payload: bytes | None = None) -> list[tuple[str, bytes]]:
        self._check_open()
        if not timeout > 0:
            raise ValueError(f"query timeout must be > 0, got {timeout}")
        keyexpr = selector.split("?", 1)[0]
        check_keyexpr(keyexpr)
        self.counters["queries_sent"] += 1
        arrivals: list[tuple[float, str, bytes]] = []
        for t in self.hub._peers(self.name):
            for q in list(t._queryables):
                if not intersects(q.keyexpr, keyexpr):
                    continue
                there = self.hub._fate(self.name, t.name, q.keyexpr)
                if there is None:
                    continue
                reply_key = q.keyexpr if is_concrete(q.keyexpr) else keyexpr
                reply = run_handler(t.counters, "queryable", keyexpr, t._handlers[id(q)], keyexpr, payload)
                if reply is None:
                    continue
                if not isinstance(reply, (bytes, bytearray)):
                    t.counters["reply_errors"] += 1
                    continue
                t.counters["queries_served"] += 1
                back = self.hub._fate(t.name, self.name, reply_key)
                if back is not None and there + back <= timeout:
                    arrivals.append((there + back, reply_key, bytes(reply)))
        if arrivals:
            await asyncio.sleep(max(a[0] for a in arrivals))
        else:
            await asyncio.sleep(0)
        self.counters["replies_received"] += len(arrivals)
        return [(k, p) for _, k, p in sorted(arrivals, key=lambda a: a[0])]

    def liveliness_token(self, key: str) -> Declaration:
        if not is_concrete(check_keyexpr(key)):
            raise ValueError(f"a liveliness token needs a concrete key, got {key!r}")
        decl = self._declare("token", key, self._tokens, None,
                             on_close=lambda d: self.hub._token_changed(self, d.keyexpr, False))
        self.hub._token_changed(self, key, True)
        return decl

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> Declaration:
        decl = self._declare("liveliness_watcher", keyexpr, self._watchers, handler)
        for key in self.hub._tokens_visible_to(self, keyexpr):  # like Zenoh's history=True
            self._schedule(0.0, self._call_watcher, decl, key, True)
        return decl

    async def close(self) -> None:
        """Withdraw every declaration (peers see the tokens go) and refuse further use."""
        if self.closed:
            return
        for decl in [*self._tokens, *self._subs, *self._queryables, *self._watchers]:
            decl.close()
        self.closed = True
