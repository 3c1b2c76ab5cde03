"""The GCS's side of the fleet network: presence, publishing signed messages, status queries.

Theory of operation. The GCS opens a short-lived peer session, so before it
publishes or queries it must first *see* the fleet: a message published before
the vehicles' subscriptions have reached the new session goes nowhere. A
vehicle declares its subscriptions and queryables before its liveliness token
(``uav/<fleet>/v/<id>/alive``), and a peer's declarations arrive in order, so
once the GCS sees a vehicle's token it can reach that vehicle. :meth:`Link.presence`
waits for the tokens the command needs (bounded by a deadline); a session that
sees none still publishes or queries, in case presence is hidden by an ACL.

The transport is injected (:data:`Opener`), so tests drive the same code over the
in-memory hub of ``agentd.testing``.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Collection
from dataclasses import dataclass, field
from typing import Any

from agentd import wire
from agentd.errors import PeerProtocolError
from agentd.transport.base import Transport
from agentd.transport.keys import Keys
from gcs.config import GcsConfig

Opener = Callable[[GcsConfig], Awaitable[Transport]]
SETTLE_S = 0.3  # with no list of vehicles to wait for, stop once no new one appeared for this long
LINGER_S = 0.2  # after a publication, before closing: let the session flush it


async def open_zenoh(config: GcsConfig) -> Transport:
    """A Zenoh peer session from the global options (imported lazily: Zenoh is a native library)."""
    from agentd.transport.zenoh_transport import ZenohTransport, make_config

    return await ZenohTransport.open(make_config(config.zenoh_config, connect=config.connect))


@dataclass
class StatusPoll:
    """One round of status replies: each vehicle's status dict, and the replies that were dropped."""

    statuses: dict[int, dict[str, Any]] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


class Link:
    """A transport plus the fleet's key space, with the few operations the GCS needs."""

    def __init__(self, transport: Transport, keys: Keys) -> None:
        self.transport = transport
        self.keys = keys
        self.alive: set[int] = set()
        self._watch = transport.watch_liveliness(keys.alive("*"), self._on_alive)

    def _on_alive(self, key: str, alive: bool) -> None:
        info = self.keys.parse(key)
        if info is None or info.vehicle is None:
            return
        if alive:
            self.alive.add(info.vehicle)
        else:
            self.alive.discard(info.vehicle)

    async def presence(self, want: Collection[int] | None, deadline: float, *, settle: float = SETTLE_S) -> set[int]:
        """Wait (at most until monotonic ``deadline``) for every vehicle in ``want`` to be alive.

        With ``want=None``: until at least one vehicle is alive and no new one has
        appeared for ``settle`` seconds. Returns the vehicles seen alive.
        """
        wanted = set(want) if want is not None else None
        seen_count, quiet_since = 0, time.monotonic()
        while time.monotonic() < deadline:
            if wanted is not None and wanted <= self.alive:
                break
            if len(self.alive) != seen_count:
                seen_count, quiet_since = len(self.alive), time.monotonic()
            elif wanted is None and self.alive and time.monotonic() - quiet_since >= settle:
                break
            await asyncio.sleep(0.02)
        return set(self.alive)

    async def publish(self, key: str, payload: bytes) -> None:
        """Publish and give the session a moment to send it before anything closes it."""
        await self.transport.publish(key, payload)
        await asyncio.sleep(LINGER_S)

    async def statuses(self, timeout: float) -> StatusPoll:
        """Query every vehicle's status queryable once; malformed replies are reported, not fatal."""
        poll = StatusPoll()
        replies = await self.transport.query(self.keys.status("*"), timeout=timeout,
                                             payload=wire.encode(wire.StatusQuery(), sender="gcs"))
        for key, payload in replies:
            try:
                msg = wire.decode(payload)
                if not isinstance(msg, wire.StatusReply):
                    raise PeerProtocolError(f"expected a status_reply, got {msg.TYPE}")
            except PeerProtocolError as e:
                poll.problems.append(f"{key}: reply dropped ({e})")
                continue
            status = dict(msg.status)
            status.setdefault("vehicle", msg.vehicle)
            status.setdefault("t", msg.t)
            poll.statuses[msg.vehicle] = status
        return poll

    async def close(self) -> None:
        self._watch.close()
        await self.transport.close()
