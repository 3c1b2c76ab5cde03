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

Trust. A status reply is believed only as far as the mission the GCS holds
allows: when that mission (operator-signed, fetched with :meth:`Link.mission`,
or a local file) lists vehicle keys, :meth:`Link.statuses` keeps a reply only
if the vehicle it names signed it (docs/PROTOCOL.md, "Vehicle identity");
anything else on the network could answer ``v/<N>/status`` as vehicle N.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

from agentd import wire
from agentd.errors import MissionError, PeerProtocolError
from agentd.model.mission import Mission
from agentd.model.template import parse_mission
from agentd.security import PeerKeys, Verifier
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
    signed: bool = False  # some reply carried a signature: the fleet flies with vehicle identity


@dataclass
class MissionFetch:
    """The newest authentic mission the vehicles serve (None if none did), and the offers that were dropped."""

    mission: Mission | None = None
    problems: list[str] = field(default_factory=list)

    def instead_of(self, held: Mission | None) -> Mission | None:
        """The fetched mission if it is to replace ``held``: never an older revision a laggard still serves."""
        if self.mission is not None and (held is None or self.mission.revision >= held.revision):
            return self.mission
        return None


def newer_revision(mission: Mission | None, statuses: Mapping[int, Mapping[str, Any]]) -> bool:
    """Whether to fetch the fleet's mission (again): none held, or a vehicle says it flies a newer revision."""
    revs = [s.get("revision") for s in statuses.values() if type(s.get("revision")) is int]
    return mission is None or bool(revs and max(revs) > mission.revision)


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

    async def statuses(self, timeout: float, keys: PeerKeys | None = None) -> StatusPoll:
        """Query every vehicle's status queryable once; malformed replies are reported, not fatal.

        With ``keys`` (the vehicle keys of the mission the GCS trusts) a reply
        counts only if the vehicle it names signed it; of two genuine replies
        of one vehicle the later (``t``) counts. Without, every well-formed
        reply counts, the last of a vehicle winning.
        """
        poll = StatusPoll()
        replies = await self.transport.query(self.keys.status("*"), timeout=timeout,
                                             payload=wire.encode(wire.StatusQuery(), sender="gcs"))
        kept: dict[int, tuple[str, float]] = {}  # with keys: where each vehicle's reply came from, and its t
        for key, payload in replies:
            try:
                env = wire.decode_envelope(payload)
                msg = env.message
                if not isinstance(msg, wire.StatusReply):
                    raise PeerProtocolError(f"expected a status_reply, got {msg.TYPE}")
                poll.signed = poll.signed or env.sig is not None
                if keys is not None:
                    keys.verify(env)
            except PeerProtocolError as e:
                poll.problems.append(f"{key}: reply dropped ({e})")
                continue
            if keys is not None and msg.vehicle in kept:  # two genuine replies: the older one is played again
                first_key, first_t = kept[msg.vehicle]
                newer = msg.t > first_t
                old_key, old_t, new_t = (first_key, first_t, msg.t) if newer else (key, msg.t, first_t)
                poll.problems.append(f"{old_key}: reply dropped (replayed: vehicle {msg.vehicle} signed it at "
                                     f"t={old_t:g}, and another reply at t={new_t:g})")
                if not newer:
                    continue
            kept[msg.vehicle] = (key, msg.t)
            status = dict(msg.status)
            status.setdefault("vehicle", msg.vehicle)
            status.setdefault("t", msg.t)
            poll.statuses[msg.vehicle] = status
        return poll

    async def mission(self, verifier: Verifier, timeout: float) -> MissionFetch:
        """Ask the vehicles for the signed mission they fly; the newest one ``verifier`` finds authentic.

        An offer not signed by a key the verifier trusts, or one whose mission
        does not parse, is reported in ``problems``; the replay guard is not
        consulted (every vehicle serves the same bytes) and nothing is recorded.
        """
        fetch = MissionFetch()
        best: wire.MissionOffer | None = None
        for key, payload in await self.transport.query(self.keys.mission(), timeout=timeout):
            try:
                msg = verifier.authentic(payload).message
            except PeerProtocolError as e:
                fetch.problems.append(f"{key}: mission dropped ({e})")
                continue
            if isinstance(msg, wire.MissionOffer) and (best is None or msg.revision > best.revision):
                best = msg
        if best is not None:
            try:
                fetch.mission = parse_mission(best.mission, source=f"mission revision {best.revision}")
            except MissionError as e:
                fetch.problems.append(f"{self.keys.mission()}: mission dropped ({e})")
        return fetch

    async def close(self) -> None:
        self._watch.close()
        await self.transport.close()
