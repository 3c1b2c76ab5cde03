"""What reaches the agent from the network and the autopilot, turned into perceptions.

Every Zenoh handler here runs on the asyncio loop (the transport guarantees
it). Each payload is decoded and validated; anything malformed is dropped,
counted and logged, never fatal. GCS missions and commands must pass the
``Verifier`` (trusted Ed25519 key, fresh revision). Valid messages become
perceptions on the agent's queue; peer proposals also go straight to the
negotiation inbox, so a negotiation in progress never waits behind the queue.
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any, TypeVar

from agentd import wire
from agentd.autopilot import Telemetry
from agentd.daemon.beliefs import PeerBelief
from agentd.daemon.catchup import CONSTRAINT_KINDS
from agentd.daemon.negotiation import from_wire
from agentd.daemon.perceptions import (MissionAccepted, NewNoFlyZone, NewThreat, OperatorCommand, PeerObservation,
                                       PeerPresence, PeerState, TelemetryUpdate)
from agentd.errors import MissionError, PeerProtocolError
from agentd.model.template import parse_mission, parse_no_fly_zone, parse_threat
from agentd.security import Verified

if TYPE_CHECKING:
    from agentd.daemon.agent import Agent

log = logging.getLogger("agentd.agent")
M = TypeVar("M")


class Inbound:
    """The agent's message handlers (a mixin of ``Agent``: they read and feed its state)."""

    def _drop(self: "Agent", what: str, error: Exception) -> None:
        self.counters["dropped_messages"] += 1
        log.warning("message.dropped kind=%s reason=%s", what, error)

    def _on_proposal(self: "Agent", key: str, payload: bytes) -> None:
        info = self.keys.parse(key)
        msg = self._decoded(payload, wire.Proposal, "proposal", info.vehicle if info is not None else -1)
        if msg is None or msg.vehicle == self.vid or self.beliefs.problem is None or self.beliefs.mission is None:
            return
        self.links.heard(msg.vehicle, msg.sent_at, self.clock.now())
        if msg.revision != self.beliefs.revision:
            self.counters["revision_mismatch"] += 1
            return
        core = from_wire(msg, self.beliefs.problem, self.beliefs.mission)
        if core is None:
            return self._drop("proposal", PeerProtocolError("names unknown targets"))
        self.inbox.put(core)
        self.beliefs.peers.setdefault(msg.vehicle, PeerBelief()).proposal = msg

    def _decoded(self: "Agent", payload: bytes, cls: type[M], what: str, vehicle: int | None = None) -> M | None:
        """``payload`` as a ``cls`` message (of ``vehicle``, when given); None once dropped and counted."""
        try:
            msg = wire.decode(payload)
            if not isinstance(msg, cls) or (vehicle is not None and getattr(msg, "vehicle", None) != vehicle):
                whose = "" if vehicle is None else f" of vehicle {vehicle}"
                raise PeerProtocolError(f"not a {cls.TYPE} message{whose}")  # type: ignore[attr-defined]
        except PeerProtocolError as e:
            self._drop(what, e)
            return None
        return msg

    def _on_obs(self: "Agent", key: str, payload: bytes) -> None:
        msg = self._decoded(payload, wire.Observation, "observation")
        if msg is None:
            return
        if msg.vehicle != self.vid and (msg.vehicle, msg.seq) not in self._seen_obs:
            # Peers' observations are logged too: a restarted daemon recovers the whole idleness picture.
            self._seen_obs.add((msg.vehicle, msg.seq))
            self.store.append_observation(msg)
            self.queue.put_nowait(PeerObservation(observation=msg))

    def _on_state(self: "Agent", key: str, payload: bytes) -> None:
        msg = self._decoded(payload, wire.VehicleState, "state")
        if msg is not None and msg.vehicle != self.vid:
            self.links.state(msg.vehicle, msg.t, self.clock.now(), msg.echo, self.vid)
            self.queue.put_nowait(PeerState(state=msg))
            self._catch_up(msg)

    def _on_alive(self: "Agent", key: str, alive: bool) -> None:
        info = self.keys.parse(key)
        if info is not None and info.vehicle is not None and info.vehicle != self.vid:
            self.queue.put_nowait(PeerPresence(vehicle=info.vehicle, alive=alive))
            self.beliefs.peers.setdefault(info.vehicle, PeerBelief()).alive = alive

    def _verified(self: "Agent", payload: bytes, kind: str) -> Verified | None:
        try:
            verified = self.verifier.check(payload)
            self.verifier.accept(verified)
            return verified
        except PeerProtocolError as e:
            if getattr(e, "reason", None) == "duplicate":
                return None  # a re-announcement or a peer re-serving what we hold: benign (the verifier logs it)
            self.counters["rejected_gcs"] += 1
            log.warning("gcs.rejected kind=%s reason=%s", kind, e)
            return None

    def _on_mission(self: "Agent", key: str, payload: bytes) -> None:
        verified = self._verified(payload, "mission")
        msg = verified.message if verified is not None else None
        if not isinstance(msg, wire.MissionOffer):
            return
        if msg.revision <= self.beliefs.revision:
            return
        try:
            mission = parse_mission(msg.mission, source=f"mission revision {msg.revision}")
            if self.vid not in {v.id for v in mission.vehicles}:
                raise MissionError(f"vehicle {self.vid} is not in its vehicles list", source=mission.name, path="vehicles")
        except MissionError as e:
            self.counters["rejected_gcs"] += 1
            log.warning("mission.rejected revision=%d error=%s", msg.revision, e)
            return
        self._mission_envelope = payload
        self._mission_issued_at = msg.issued_at
        self.store.save_mission(msg.revision, msg.mission, envelope=payload)
        self.store.save_replay_guard(self.verifier.export_guard())
        self.queue.put_nowait(MissionAccepted(revision=msg.revision, mission=mission))

    def _on_cmd(self: "Agent", key: str, payload: bytes) -> None:
        verified = self._verified(payload, "command")
        msg = verified.message if verified is not None else None
        if verified is None or not isinstance(msg, wire.Command):
            return
        self.store.save_replay_guard(self.verifier.export_guard())
        try:
            if msg.kind in CONSTRAINT_KINDS:
                self._take_constraint(msg, bytes(payload), verified.digest, source="gcs")
            else:
                self.queue.put_nowait(OperatorCommand(command=msg))
        except MissionError as e:
            self.counters["rejected_gcs"] += 1
            log.warning("command.rejected kind=%s error=%s", msg.kind, e)

    def _add_constraint(self: "Agent", kind: str, args: dict[str, Any]) -> None:
        """Queue an operator's no-fly zone or threat (MissionError when its shape is bad)."""
        if kind == "nfz_add":
            self.queue.put_nowait(NewNoFlyZone(zone=parse_no_fly_zone(args, source="nfz_add command")))
        else:
            self.queue.put_nowait(NewThreat(threat=parse_threat(args, source="threat_add command")))

    def _on_telemetry(self: "Agent", tel: Telemetry) -> None:
        loop = asyncio.get_running_loop()
        if loop.time() - self._telemetry_at >= 0.05:
            self._telemetry_at = loop.time()
            self.queue.put_nowait(TelemetryUpdate(telemetry=tel))
