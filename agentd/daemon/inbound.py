"""What reaches the agent from the network and the autopilot, turned into perceptions.

Every Zenoh handler here runs on the asyncio loop (the transport guarantees
it). Each payload is decoded and validated; anything malformed is dropped,
counted and logged, never fatal. GCS missions and commands must pass the
``Verifier`` (trusted Ed25519 key, this fleet, fresh revision) and then the
daemon's own checks (addressee, mission revision, a well-formed zone, goal or
template); only a message that passed them all advances the replay guard.
When the mission lists vehicle keys, a peer's message must also be signed by
the vehicle it names and be newer than its last (``_decoded``, ``_fresh``;
docs/PROTOCOL.md "Vehicle identity"), and only such verified word keeps a peer
present. Valid messages become perceptions on the agent's queue; peer
proposals also go straight to the negotiation inbox, so a negotiation in
progress never waits behind the queue.
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any, Callable, TypeVar

from agentd import wire
from agentd.daemon import plausibility
from agentd.daemon.plausibility import RateLimitedLog
from agentd.autopilot import Telemetry
from agentd.daemon.beliefs import PeerBelief
from agentd.daemon.negotiation import from_wire
from agentd.daemon.view import Host
from agentd.daemon.zones import CONSTRAINT_KINDS
from agentd.daemon.perceptions import (MissionAccepted, NewNoFlyZone, NewThreat, OperatorCommand, PeerObservation,
                                       PeerPresence, PeerState, TelemetryUpdate)
from agentd.errors import MissionError, PeerProtocolError
from agentd.model.template import parse_goal, parse_mission, parse_no_fly_zone, parse_threat
from agentd.security import (LinkKeys, PeerKeys, ReplayGuard, SigningKey, Verified, identity_problem, mission_keys,
                             sign_peer)

log = logging.getLogger("agentd.agent")
M = TypeVar("M")


class Inbound(Host):
    """The agent's message handlers (a mixin of ``Agent``: they read and feed its state, ``view.HandlerHost``)."""

    _drop_log: RateLimitedLog  # made on the first drop
    replay_guard: ReplayGuard  # the newest verified message per (peer, type), with identity on
    vehicle_key: SigningKey | None  # our own key (agentd --vehicle-key)
    link_keys: LinkKeys | None  # our pair keys with peers (with a vehicle key)
    _peer_keys: tuple[object, PeerKeys | None]  # (the mission's vehicles, their keys), made on first use

    def _drop(self, what: str, error: Exception | str, reason: str | None = None) -> None:
        """Count a refused message in ``dropped_messages`` and ``dropped_<reason>``; warn, rate-limited."""
        reason = reason or getattr(error, "reason", None) or "bad_message"
        self.counters["dropped_messages"] += 1
        name = f"dropped_{reason}"
        self.counters[name] = self.counters.get(name, 0) + 1
        if not hasattr(self, "_drop_log"):
            self._drop_log = RateLimitedLog(log)
        self._drop_log.warning(what, reason, str(error))

    def _persist_later(self, what: str, write: Callable[..., None], *args: Any) -> asyncio.Future[bool]:
        """Hand a store write to its writer thread (never fsync on the loop); the future says whether it landed."""
        done: asyncio.Future[bool] = asyncio.get_running_loop().create_future()

        def landed(write_future: asyncio.Future[None]) -> None:
            error = write_future.exception()
            if error is not None:
                self.counters["store_write_errors"] += 1
                log.error("store.write_failed what=%s error=%s", what, error, extra={"event": "store.write_failed"})
            done.set_result(error is None)

        asyncio.wrap_future(self.store.later(write, *args)).add_done_callback(landed)
        return done

    _members_of: tuple[object, frozenset[int]] | None = None  # (mission, its ids): asked of every message

    def _members(self) -> frozenset[int] | None:
        """The vehicle ids of the current mission (None while there is none)."""
        mission = self.beliefs.mission
        if mission is None:
            return None
        if self._members_of is None or self._members_of[0] is not mission:
            self._members_of = (mission, frozenset(v.id for v in mission.vehicles))
        return self._members_of[1]

    def _believable(self, what: str, vehicle: int, t: float) -> bool:
        """A decoded peer message is from a vehicle of the mission, at a time our clock allows; else dropped."""
        problem = plausibility.member_problem(vehicle, self._members())
        if problem is not None:
            self._drop(what, problem, plausibility.UNKNOWN_VEHICLE)
            return False
        problem = plausibility.time_problem(t, self.clock.now(), self.clock.speedup)
        if problem is not None:
            self._drop(what, f"vehicle {vehicle}: {problem}", plausibility.IMPLAUSIBLE_TIME)
            return False
        return True

    def _on_proposal(self, key: str, payload: bytes) -> None:
        handed = time.monotonic()  # the epoch trace's times (NegotiationDriver.trace); nothing decides on them
        received = getattr(self.transport, "received_at", None)
        msg = self._decoded(payload, wire.Proposal, "proposal", self._key_vehicle(key))
        if msg is None or msg.vehicle == self.vid or self.beliefs.problem is None or self.beliefs.mission is None:
            return
        if not self._believable("proposal", msg.vehicle, msg.sent_at) or not self._fresh("proposal", msg):
            return
        problem = plausibility.epoch_problem(msg.epoch, self.clock.now(), self.beliefs.mission.epoch_s,
                                             self.clock.speedup)
        if problem is not None:
            return self._drop("proposal", f"vehicle {msg.vehicle}: {problem}", plausibility.FUTURE_EPOCH)
        self.links.heard(msg.vehicle, msg.sent_at, self.clock.now())
        if msg.revision != self.beliefs.revision:
            self.counters["revision_mismatch"] += 1
            return
        core = from_wire(msg, self.beliefs.problem, self.beliefs.mission)
        if core is None:
            return self._drop("proposal", f"vehicle {msg.vehicle} names unknown targets", plausibility.UNKNOWN_TARGET)
        # the peer's publication in our monotonic time: its sent_at is on the shared clock
        sent = time.monotonic() - (self.clock.now() - msg.sent_at) / self.clock.speedup
        self.inbox.put(core, sent=sent, received=received, handed=handed)
        self.beliefs.peers.setdefault(msg.vehicle, PeerBelief()).proposal = msg

    def _key_vehicle(self, key: str) -> int:
        """The vehicle id the key expression names (-1 if none: then no body can match it)."""
        info = self.keys.parse(key)
        return info.vehicle if info is not None and isinstance(info.vehicle, int) else -1

    def _decoded(self, payload: bytes, cls: type[M], what: str, vehicle: int | None = None) -> M | None:
        """``payload`` as a ``cls`` message (of ``vehicle``, when given); None once dropped and counted.

        When the mission lists vehicle keys, a peer's message must also carry
        that vehicle's signature (``security.PeerKeys``); one of a vehicle the
        mission does not have is refused here, as it has no key to check.
        """
        try:
            env = wire.decode_envelope(payload)
            if env.message.TYPE in wire.SIGNED_TYPES:  # a GCS message on a vehicle's key: never without the verifier
                raise wire.MessageRejected("needs_verifier", f"a signed {env.message.TYPE} on a vehicle's key")
        except PeerProtocolError as e:
            self._drop(what, e)
            return None
        msg = env.message
        if not isinstance(msg, cls):
            self._drop(what, f"a {msg.TYPE} message where a {cls.TYPE} belongs", "wrong_type")  # type: ignore[attr-defined]
            return None
        sender = getattr(msg, "vehicle", None)
        if vehicle is not None and sender != vehicle:
            # the mTLS ACL lets a vehicle publish only under its own key: the key is who sent it
            self._drop(what, f"claims vehicle {sender} on vehicle {vehicle}'s key", plausibility.WRONG_SENDER)
            return None
        keys = self.peer_keys()
        if keys is not None and sender != self.vid:
            if sender not in keys:
                self._drop(what, plausibility.member_problem(sender, self._members()) or f"vehicle {sender} has no key",
                           plausibility.UNKNOWN_VEHICLE)
                return None
            if self._tag_checks(sender, env):
                self.counters["peer_tags_checked"] += 1
                return msg
            try:
                keys.verify(env)
            except wire.MessageRejected as e:
                self._drop(what, e)
                return None
            self.counters["peer_signatures_checked"] += 1
        return msg

    def _tag_checks(self, sender: int, env: wire.Envelope) -> bool:
        """The sender's link-key tag for us covers the message (then its signature need not be checked)."""
        if self.link_keys is None or env.tags is None or not isinstance(sender, int):
            return False
        data = env.tagged_bytes
        return data is not None and self.link_keys.check(sender, data, env.tags) is True

    def _link_public(self) -> bytes | None:
        """Our link key for our states, while the mission lists vehicle keys (None otherwise)."""
        return self.link_keys.public if self.link_keys is not None and self.peer_keys() is not None else None

    def _learn_link_key(self, msg: wire.VehicleState) -> None:
        """A verified, fresh state's link key: derive our pair key with its sender (once per key)."""
        if self.link_keys is None or msg.kx is None:
            return
        try:
            if self.link_keys.learn(msg.vehicle, msg.kx):
                log.info("identity.link_key vehicle=%d (its messages are checked by tag from now on)", msg.vehicle)
        except ValueError as e:
            self._drop("state", f"vehicle {msg.vehicle}'s link key is unusable: {e}", "bad_link_key")

    def peer_keys(self) -> PeerKeys | None:
        """The current mission's vehicle keys (None when it lists none, or before a mission: messages go unsigned)."""
        mission = self.beliefs.mission
        if mission is None:
            return None
        cached = self.__dict__.get("_peer_keys")
        if cached is None or cached[0] is not mission.vehicles:  # a zone added in flight keeps the vehicles tuple
            cached = self._peer_keys = (mission.vehicles, mission_keys(mission))
        return cached[1]

    def encode(self, msg: wire.Message) -> bytes:
        """One of our messages for the wire: signed with our key when the mission lists vehicle keys, and the
        ones peers read on every epoch or state period (proposal, state, observation) tagged for each peer."""
        if self.vehicle_key is not None and self.peer_keys() is not None:
            tagged = isinstance(msg, (wire.Proposal, wire.VehicleState, wire.Observation))
            return sign_peer(msg, self.vehicle_key, self.link_keys if tagged else None)
        return wire.encode(msg)

    def _fresh(self, what: str, msg: wire.Proposal | wire.VehicleState | wire.Observation) -> bool:
        """With identity on: a verified message newer than the sender's last (else dropped as ``replayed``).

        Only a message that passed this counts as word from its vehicle for
        presence (``PeerBelief.verified_at``): a liveliness token alone does not.
        """
        if self.peer_keys() is None:
            return True
        now = self.clock.now()
        try:
            self.replay_guard.check(msg, now, self.clock.speedup)
        except wire.MessageRejected as e:
            self._drop(what, e)
            return False
        self.beliefs.peers.setdefault(msg.vehicle, PeerBelief()).verified_at = now
        return True

    def _on_obs(self, key: str, payload: bytes) -> None:
        msg = self._decoded(payload, wire.Observation, "observation", self._key_vehicle(key))
        if msg is None or msg.vehicle == self.vid or not self._believable("observation", msg.vehicle, msg.t):
            return
        if (msg.vehicle, msg.seq) in self._seen_obs:
            if self.peer_keys() is not None:  # vehicles publish each observation once: a second copy is a replay
                self._drop("observation", f"vehicle {msg.vehicle}'s observation {msg.seq} is already logged", "replayed")
            return
        if self._fresh("observation", msg):
            # Peers' observations are logged too: a restarted daemon recovers the whole idleness picture.
            self._seen_obs.add((msg.vehicle, msg.seq))
            self._persist_later("peer observation", self.store.append_observation, msg)
            self.queue.put_nowait(PeerObservation(observation=msg))

    def _on_state(self, key: str, payload: bytes) -> None:
        msg = self._decoded(payload, wire.VehicleState, "state", self._key_vehicle(key))
        if (msg is not None and msg.vehicle != self.vid and self._believable("state", msg.vehicle, msg.t)
                and self._fresh("state", msg)):
            self._learn_link_key(msg)
            self.links.state(msg.vehicle, msg.t, self.clock.now(), msg.echo, self.vid)
            self.queue.put_nowait(PeerState(state=msg))
            self._catch_up(msg)

    def _on_alive(self, key: str, alive: bool) -> None:
        info = self.keys.parse(key)
        if info is None or not isinstance(info.vehicle, int) or info.vehicle == self.vid:
            return
        problem = plausibility.member_problem(info.vehicle, self._members())
        if problem is not None:  # a ghost token must not make the fleet wait for it every round
            self._drop("liveliness", problem, plausibility.UNKNOWN_VEHICLE)
            return
        self.queue.put_nowait(PeerPresence(vehicle=info.vehicle, alive=alive))
        self.beliefs.peers.setdefault(info.vehicle, PeerBelief()).token(alive, self.clock.now())

    def _refuse(self, event: str, kind: str, reason: str, detail: object, *, logged: bool = False) -> None:
        """Count a refused GCS message in ``rejected_gcs`` and ``rejected_<reason>``; warn, rate-limited.

        ``logged``: the verifier already wrote its own (rate-limited) ``security.rejected`` line.
        """
        self.counters["rejected_gcs"] = self.counters.get("rejected_gcs", 0) + 1
        name = f"rejected_{reason}"
        self.counters[name] = self.counters.get(name, 0) + 1
        if logged:
            return
        logs = self.__dict__.setdefault("_refusal_logs", {})
        if event not in logs:
            logs[event] = RateLimitedLog(log, event=f"{event}.rejected")
        logs[event].warning(kind, reason, str(detail))

    def _checked(self, payload: bytes, event: str, cls: type[M]) -> Verified | None:
        """A GCS envelope whose signature, fleet and freshness hold, of type ``cls``; None once refused.

        Nothing is recorded in the replay guard here: the caller accepts it only
        once every other check passed, so a refused message never burns its
        revision (the legitimate resend with that revision must still get in).
        """
        try:
            verified = self.verifier.check(payload)
        except PeerProtocolError as e:
            reason = getattr(e, "reason", None) or "malformed"
            if reason != "duplicate":  # a re-announcement or a peer re-serving what we hold: benign
                self._refuse(event, "?", reason, e, logged=True)
            return None
        if not isinstance(verified.message, cls):
            self._refuse(event, verified.message.TYPE, "wrong_type",
                         f"a signed {verified.message.TYPE} where a {cls.TYPE} belongs")  # type: ignore[attr-defined]
            return None
        return verified

    def _record(self, verified: Verified) -> None:
        """Record a message that passed every check in the replay guard, and keep the guard on disk."""
        self.verifier.accept(verified)
        self.store.save_replay_guard(self.verifier.export_guard())

    def _on_mission(self, key: str, payload: bytes) -> None:
        verified = self._checked(payload, "mission", wire.MissionOffer)
        if verified is None:
            return
        msg = verified.message
        assert isinstance(msg, wire.MissionOffer)
        if msg.revision <= self.beliefs.revision:
            return  # not newer than what we fly (another key's older one, a preloaded file's): nothing to take
        try:
            mission = parse_mission(msg.mission, source=f"mission revision {msg.revision}")
            if self.vid not in {v.id for v in mission.vehicles}:
                raise MissionError(f"vehicle {self.vid} is not in its vehicles list", source=mission.name, path="vehicles")
            problem = identity_problem(mission.vehicle_keys(), self.vid, self.vehicle_key)
            if problem is not None:
                raise MissionError(problem, source=mission.name, path="vehicles")
        except MissionError as e:
            self._refuse("mission", f"revision-{msg.revision}", "invalid", e)
            return
        self._record(verified)
        self._mission_envelope = payload
        self._mission_issued_at = msg.issued_at
        self.store.save_mission(msg.revision, msg.mission, envelope=payload)
        self.queue.put_nowait(MissionAccepted(revision=msg.revision, mission=mission))

    def _on_cmd(self, key: str, payload: bytes) -> None:
        """A live GCS command, checked in the order of docs/PROTOCOL.md ("Commands: the checks")."""
        verified = self._checked(payload, "command", wire.Command)  # signature, key, fleet, not replayed
        if verified is None:
            return
        msg = verified.message
        assert isinstance(msg, wire.Command)
        if not self._addressed(msg):
            return self._refuse("command", msg.kind, "not_addressed",
                                f"addressed to vehicle {msg.target_vehicle}, this is vehicle {self.vid}")
        problem = self._revision_problem(msg)
        if problem is not None:
            return self._refuse("command", msg.kind, "wrong_revision", problem)
        try:
            if msg.kind in CONSTRAINT_KINDS:
                self._check_zone_command(msg.kind, msg.args)
            elif msg.kind == "goal":  # a bad goal must not pass every check, burn its revision, then fail
                parse_goal(msg.args, source="goal command")
        except MissionError as e:
            return self._refuse("command", msg.kind, "invalid", e)
        self._record(verified)  # only now: every check passed
        if msg.kind in CONSTRAINT_KINDS:
            self._take_constraint(msg, bytes(payload), verified.digest, source="gcs")
        else:
            self.queue.put_nowait(OperatorCommand(command=msg))

    def _revision_problem(self, cmd: wire.Command) -> str | None:
        """Why ``cmd`` does not apply to the mission revision we fly, or None (it names ours, or none)."""
        if cmd.mission_revision is None or (self.beliefs.mission is not None
                                            and cmd.mission_revision == self.beliefs.revision):
            return None
        ours = self.beliefs.revision if self.beliefs.mission is not None else None
        return f"bound to mission revision {cmd.mission_revision}, this vehicle flies {ours}"

    def _add_constraint(self, kind: str, args: dict[str, Any]) -> None:
        """Queue an operator's no-fly zone or threat (MissionError when its shape is bad)."""
        if kind == "nfz_add":
            self.queue.put_nowait(NewNoFlyZone(zone=parse_no_fly_zone(args, source="nfz_add command")))
        else:
            self.queue.put_nowait(NewThreat(threat=parse_threat(args, source="threat_add command")))

    def _on_telemetry(self, tel: Telemetry) -> None:
        loop = asyncio.get_running_loop()
        if loop.time() - self._telemetry_at >= 0.05:
            self._telemetry_at = loop.time()
            self.queue.put_nowait(TelemetryUpdate(telemetry=tel))
