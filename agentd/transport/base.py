"""The small transport interface agentd talks through, and the pieces both implementations share.

Theory of operation. A transport moves opaque bytes under key expressions:
publish/subscribe, queryables and queries, liveliness tokens and their watchers.
Every handler the daemon registers runs *on the asyncio loop* that opened the
transport, never on a network thread, so handlers may touch daemon state
without locks. Handlers must not block. An exception escaping a handler is
caught, logged (``transport.handler_error``) and counted; it never reaches the
network layer and never stops delivery to other handlers.

Implementations: :mod:`agentd.transport.memory` (linked in-memory hub for unit
tests, with drop/delay hooks and link cuts) and
:mod:`agentd.transport.zenoh_transport` (Eclipse Zenoh, peer mode).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Protocol

from agentd.errors import AgentError

log = logging.getLogger("agentd.transport")

SampleHandler = Callable[[str, bytes], None]
QueryHandler = Callable[[str, "bytes | None"], "bytes | None"]
LivelinessHandler = Callable[[str, bool], None]

COUNTERS = (
    "published",  # payloads handed to the network
    "samples_in",  # samples that reached this transport from the network (Zenoh: on its threads, before the loop)
    "delivered",  # samples handed to subscriber handlers
    "handler_errors",  # exceptions raised by subscriber/liveliness/queryable handlers
    "overflow_dropped",  # samples dropped because the loop had too many pending
    "loop_wakeups",  # times a network thread woke the loop for arrivals (Zenoh: one per burst, not per sample)
    "queries_served",  # replies sent by our queryables
    "queries_sent",  # queries issued
    "replies_received",  # replies collected by our queries
    "reply_errors",  # error replies or replies that could not be sent
)


class TransportError(AgentError):
    """The transport could not do what was asked (closed, refused by the network layer)."""


class Closeable(Protocol):
    """A declaration (subscription, queryable, token, watcher) that can be withdrawn."""

    def close(self) -> None: ...


class Transport(Protocol):
    """What agentd needs from the fleet network."""

    counters: dict[str, int]

    async def publish(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, keyexpr: str, handler: SampleHandler) -> Closeable: ...

    def queryable(self, keyexpr: str, handler: QueryHandler) -> Closeable: ...

    async def query(self, selector: str, *, timeout: float, payload: bytes | None = None) -> list[tuple[str, bytes]]: ...

    def liveliness_token(self, key: str) -> Closeable: ...

    def watch_liveliness(self, keyexpr: str, handler: LivelinessHandler) -> Closeable: ...

    async def close(self) -> None: ...


def new_counters() -> dict[str, int]:
    return {name: 0 for name in COUNTERS}


class Declaration:
    """A closeable handle: runs its undeclare action once, and says whether it is still open."""

    def __init__(self, kind: str, keyexpr: str, undeclare: Callable[[], None] | None = None) -> None:
        self.kind = kind
        self.keyexpr = keyexpr
        self._undeclare = undeclare
        self.closed = False

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        action, self._undeclare = self._undeclare, None
        if action is not None:
            try:
                action()
            except Exception:  # undeclaring after the session closed is harmless; never raise from close
                log.debug("transport.undeclare_failed kind=%s key=%s", self.kind, self.keyexpr, exc_info=True)

    def __repr__(self) -> str:
        return f"<{self.kind} {self.keyexpr}{' closed' if self.closed else ''}>"


def run_handler(counters: dict[str, int], kind: str, key: str, handler: Callable[..., Any], *args: Any) -> Any:
    """Call a daemon handler on the loop; log and count what it raises, return None then."""
    try:
        return handler(*args)
    except Exception as e:
        counters["handler_errors"] += 1
        log.warning("transport.handler_error kind=%s key=%s error=%r", kind, key, e,
                    exc_info=True, extra={"event": "transport.handler_error", "key": key})
        return None
