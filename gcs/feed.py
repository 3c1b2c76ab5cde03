"""What ``gcs serve`` hears from the fleet: states, observations, status polls, zones, the mission.

Theory of operation. The feed is one GCS peer session (:class:`gcs.link.Link`,
the same code as every other ``gcs`` command) that stays open. Vehicle
``state`` and ``obs`` publications are decoded as they arrive; the status
queryables are polled every :data:`STATUS_PERIOD_S` (counters, zones in force,
the waypoints each autopilot holds); the vehicles' constraint sets every
:data:`ZONES_PERIOD_S`, so zones added by any operator (``gcs nfz add`` in a
terminal too) are drawn, each signature checked with the GCS public key. When
the mission lists vehicle keys, a state, observation or status reply counts
only if the vehicle it names signed it; without ``--mission`` the signed
mission is fetched before the first status round, so no reply is taken
unchecked while the fleet serves one (if none does, the replies are shown and
the log says once that they are unverified). A malformed message is dropped,
counted and logged; nothing a vehicle sends can stop the feed.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any

from agentd import wire
from agentd.daemon.catchup import CONSTRAINT_KINDS, active_zones
from agentd.errors import PeerProtocolError
from agentd.security import PeerKeys, Verifier, mission_keys
from agentd.transport.base import Closeable, TransportError
from gcs.link import Link, newer_revision
from gcs.live import FleetView

log = logging.getLogger("gcs.serve")
STATUS_PERIOD_S = 1.0  # status replies are a few kB each: once a second is plenty for counters
STATUS_TIMEOUT_S = 0.8
ZONES_PERIOD_S = 2.0
MISSION_RETRY_S = 2.0  # at most this often, a dropped status reply makes the feed fetch the mission again


class Feed:
    """Keeps a :class:`FleetView` up to date from one open :class:`Link`."""

    def __init__(self, link: Link, view: FleetView, verifier: Verifier | None, *, fetch_mission: bool) -> None:
        self.link, self.view, self.verifier = link, view, verifier
        self.fetch_mission = fetch_mission
        self.counters = view.counters
        self._decls: list[Closeable] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._keys_of: object = None  # the mission's vehicles tuple the keys below were made from
        self._keys: PeerKeys | None = None
        self._fetched_at = -MISSION_RETRY_S
        self._warned_unverified = False

    def start(self) -> None:
        k, t = self.link.keys, self.link.transport
        self._decls += [t.subscribe(k.state("*"), self._on_state), t.subscribe(k.obs("*"), self._on_obs),
                        t.watch_liveliness(k.alive("*"), self._on_alive)]
        loop = asyncio.get_running_loop()
        self._tasks += [loop.create_task(self._every(STATUS_PERIOD_S, self.poll_status)),
                        loop.create_task(self._every(ZONES_PERIOD_S, self.poll_zones))]

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        for d in self._decls:
            d.close()

    def _drop(self, key: str, why: str) -> None:
        self.counters["dropped"] += 1
        log.warning("serve.dropped key=%s reason=%s", key, why)

    def _decoded(self, key: str, payload: bytes, kind: type) -> Any:
        """A ``kind`` message of the key's vehicle, signed by it when the mission lists vehicle keys; else dropped."""
        try:
            env = wire.decode_envelope(payload)  # once: the message and what its signature covers
        except PeerProtocolError as e:
            self._drop(key, str(e))
            return None
        msg = env.message
        info = self.link.keys.parse(key)
        if not isinstance(msg, kind) or info is None or getattr(msg, "vehicle", None) != info.vehicle:
            self._drop(key, f"expected a {kind.TYPE} from the vehicle of the key, got {msg.TYPE}")
            return None
        keys = self._peer_keys()
        if keys is not None:  # the map shows only what the vehicle itself said (docs/PROTOCOL.md "Vehicle identity")
            try:
                keys.verify(env)
            except wire.MessageRejected as e:
                self._drop(key, str(e))
                return None
        return msg

    def _peer_keys(self) -> PeerKeys | None:
        """The vehicle keys of the mission on the map (None when it lists none, or there is none yet)."""
        mission = self.view.mission
        if mission is None:
            return None
        if self._keys_of is not mission.vehicles:
            self._keys_of, self._keys = mission.vehicles, mission_keys(mission)
        return self._keys

    def _on_state(self, key: str, payload: bytes) -> None:
        msg = self._decoded(key, payload, wire.VehicleState)
        if msg is not None:
            self.view.on_state(msg, time.monotonic())

    def _on_obs(self, key: str, payload: bytes) -> None:
        msg = self._decoded(key, payload, wire.Observation)
        if msg is not None:
            self.view.on_observation(msg)

    def _on_alive(self, key: str, alive: bool) -> None:
        info = self.link.keys.parse(key)
        if info is not None and info.vehicle is not None:
            self.view.on_alive(info.vehicle, alive)

    async def _every(self, period: float, job: Any) -> None:
        """Run ``job`` every ``period`` s for ever; a failure is logged and the next round runs (the map stays live)."""
        while True:
            started = time.monotonic()
            try:
                await job()
            except (TransportError, OSError) as e:
                log.warning("serve.poll_failed job=%s error=%s", job.__name__, e)
            except Exception:  # noqa: BLE001 - a bug in one poll must not freeze the operator's map
                log.exception("serve.poll_crashed job=%s", job.__name__)
            await asyncio.sleep(max(0.05, period - (time.monotonic() - started)))

    async def poll_status(self) -> None:
        """One status round, each reply checked against the mission's vehicle keys; the mission fetched as needed.

        Fetched before the round while there is none (so the first replies are
        checked too), and after it when a vehicle flies a newer revision, or a
        reply was dropped (its vehicle may sign with a key only a newer
        revision lists), at most every :data:`MISSION_RETRY_S`.
        """
        if self.fetch_mission and self.view.mission is None:
            await self.poll_mission()
        poll = await self.link.statuses(STATUS_TIMEOUT_S, self._peer_keys())
        for problem in poll.problems:
            self._drop("status", problem)
        for vid, status in poll.statuses.items():
            self.view.on_status(vid, status)
        if self.view.mission is None:
            if poll.statuses and poll.signed and not self._warned_unverified:
                self._warned_unverified = True
                log.warning("serve.status_unverified no vehicle serves a mission signed by --key yet: the status "
                            "replies are shown unchecked against the vehicles' keys (--mission FILE checks them)")
        elif self.fetch_mission and (newer_revision(self.view.mission, poll.statuses) or (
                poll.problems and time.monotonic() - self._fetched_at >= MISSION_RETRY_S)):
            await self.poll_mission()

    async def poll_mission(self) -> None:
        """Ask the vehicles for the signed mission they fly and adopt the newest authentic one."""
        if self.verifier is None:
            return
        self._fetched_at = time.monotonic()
        fetch = await self.link.mission(self.verifier, STATUS_TIMEOUT_S)
        for problem in fetch.problems:
            self._drop("mission", problem)
        newer = fetch.instead_of(self.view.mission)
        if newer is not None:
            self.view.set_mission(newer)

    async def poll_zones(self) -> None:
        """The zones added in flight that are in force, from every vehicle's signed constraint set."""
        if self.verifier is None or self.view.mission is None:
            return
        rev = self.view.mission.revision
        entries: dict[str, dict[str, Any]] = {}
        for key, payload in await self.link.transport.query(self.link.keys.constraints("*"), timeout=STATUS_TIMEOUT_S):
            msg = self._decoded(key, payload, wire.ConstraintSet)
            if msg is None or msg.revision != rev:
                continue
            for envelope in msg.commands:
                try:
                    verified = self.verifier.authentic(envelope)
                except PeerProtocolError as e:
                    self._drop(key, f"relayed command: {e}")
                    continue
                cmd = verified.message
                if isinstance(cmd, wire.Command) and cmd.kind in CONSTRAINT_KINDS:
                    entries[verified.digest] = {"kind": cmd.kind, "args": cmd.args, "issued_at": cmd.issued_at,
                                                "revision": cmd.revision}
        zones = []
        for (kind, zid), e in sorted(active_zones(list(entries.values())).items()):
            polygon = e["args"].get("polygon")
            if isinstance(polygon, list):
                zones.append({"kind": kind, "id": zid, "polygon": polygon, "penalty": e["args"].get("penalty"),
                              "template": False})
        self.view.zones = zones
