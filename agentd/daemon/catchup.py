"""Catching up with the fleet: the mission revision and the in-flight zones a vehicle missed.

Theory of operation. Zenoh publications are not stored: a vehicle that was out
of radio range, stalled or rebooting when the GCS published a new mission or
added a no-fly zone never receives it. Its peers did, and they keep the exact
signed envelopes. Every vehicle's periodic ``state`` carries the mission
revision it flies and a short digest of the zones added in flight to it. On a
peer's state:

- a *higher* revision than ours (or any, while we have none) means we missed an
  upload: we query ``gcs/mission``, which every vehicle holding the mission
  answers with the GCS's signed envelope, and take it through the normal
  mission path (signature, replay guard, validation);
- the *same* revision with a *different* zone digest means one of us missed a
  zone: we query that peer's ``v/<id>/constraints`` and take every signed zone
  command (``nfz_add``, ``threat_add``, ``nfz_remove``, ``threat_remove``) we
  do not hold yet. The peer only relays; each envelope's GCS signature is
  checked here (``Verifier.authentic``), so a peer can withhold a zone but never
  invent one. A relayed command applies to our mission only if the GCS signed
  it no earlier than it signed that mission.

The set of zone commands only ever grows within a revision (a grow-only set),
and the zones in force are a function of that set alone (``active_zones``: per
zone, the latest command decides), so two vehicles that exchange their sets
converge on the same zones whatever order the commands reached them in. The set
itself, typed, is the ``ZoneCommands`` component (``zones.py``) the agent holds
as ``zone_commands``; this mixin is what the agent does with it and with its
peers. Queries are rate-limited per peer.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from agentd import wire
from agentd.daemon.perceptions import ZonesLifted
from agentd.daemon.view import Host
from agentd.daemon.zones import ADD_KINDS, CONSTRAINT_KINDS, ZoneCommand, active_zones, constraint_digest
from agentd.errors import MissionError, PeerProtocolError
from agentd.model.template import parse_no_fly_zone, parse_threat, parse_zone_id

log = logging.getLogger("agentd.agent")

QUERY_INTERVAL_S = 2.0  # wall seconds between two catch-up queries to the same peer
QUERY_TIMEOUT_S = 1.0

__all__ = ["ADD_KINDS", "CONSTRAINT_KINDS", "Catchup", "QUERY_INTERVAL_S", "QUERY_TIMEOUT_S", "active_zones",
           "constraint_digest"]


class Catchup(Host):
    """The agent's catch-up behaviour (a mixin of ``Agent``; what it uses of the agent: ``view.HandlerHost``)."""

    def constraints_digest(self) -> str:
        return self.zone_commands.digest()

    def _take_constraint(self, cmd: wire.Command, envelope: bytes, digest: str, source: str) -> bool:
        """Take a signed zone command once (MissionError when it does not apply); False if already held."""
        if self.zone_commands.holds(digest):
            return False
        self._check_zone_command(cmd.kind, cmd.args)
        self.zone_commands.add(ZoneCommand.signed(cmd, envelope, digest))
        self.store.save_constraints(self.beliefs.revision, self.zone_commands.entries())
        if source != "gcs":
            log.info("constraint.recovered from=%s kind=%s id=%s", source, cmd.kind, cmd.args.get("id"))
        self._apply_zones()
        return True

    def _resume_constraints(self, entries: list[dict[str, Any]]) -> None:
        """Re-take the zone commands kept in the state dir (unreadable ones are logged and skipped)."""
        for e in entries:
            try:
                command = ZoneCommand.from_entry(e)
                self._check_zone_command(command.kind, dict(command.args))
                self.zone_commands.add(command)
            except MissionError as err:
                log.error("store.constraint_unreadable error=%s", err)
        self._apply_zones()

    def _check_zone_command(self, kind: str, args: dict[str, Any]) -> None:
        """MissionError unless ``kind``/``args`` make a well-formed zone command naming no template zone."""
        source = f"{kind} command"
        if self.beliefs.mission is None:
            raise MissionError("no mission yet: zones belong to a mission revision (peers will relay it with the "
                               "mission)", source=source)
        if kind == "nfz_add":
            zid = parse_no_fly_zone(args, source=source).id
        elif kind == "threat_add":
            zid = parse_threat(args, source=source).id
        else:
            zid = parse_zone_id(args, source=source)
        if self.zone_commands.is_template((kind.split("_")[0], zid)):
            raise MissionError(f"{zid!r} is a zone of the mission template: zones added or removed in flight need "
                               "their own ids (a template zone changes with a new mission revision)",
                               source=source, path="id")

    def _apply_zones(self) -> None:
        """Bring the beliefs to the zones in force: lift the removed (or redefined) ones, add the new ones."""
        lifted, added = self.zone_commands.reconcile()
        if lifted:
            self.queue.put_nowait(ZonesLifted(no_fly_zones=frozenset(z for k, z in lifted if k == "nfz"),
                                              threats=frozenset(z for k, z in lifted if k == "threat")))
            for key in lifted:
                log.info("constraint.lifted kind=%s id=%s", *key)
        for command in added:
            self._add_constraint(command.kind, dict(command.args))

    def _on_constraints_query(self, key: str, payload: bytes | None) -> bytes | None:
        if self.beliefs.mission is None:
            return None
        held = self.zone_commands.envelopes()
        return self.encode(wire.ConstraintSet(vehicle=self.vid, revision=self.beliefs.revision,
                                              commands=held[: wire.MAX_CONSTRAINTS]))

    def _catch_up(self, peer: wire.VehicleState) -> None:
        """Compare a peer's mission revision and zone digest with ours; query what we miss."""
        if peer.revision is None:
            return
        mine = self.beliefs.revision if self.beliefs.mission is not None else None
        if mine is None or peer.revision > mine:
            if self._may_query("mission"):
                asyncio.get_running_loop().create_task(self._recover_mission_from_peers())
        elif peer.revision == mine and peer.constraints != self.constraints_digest():
            if self._may_query(f"constraints/{peer.vehicle}"):
                asyncio.get_running_loop().create_task(self._recover_constraints_from(peer.vehicle))

    def _may_query(self, what: str) -> bool:
        now = asyncio.get_running_loop().time()
        if now - self._last_catchup.get(what, -QUERY_INTERVAL_S) < QUERY_INTERVAL_S:
            return False
        self._last_catchup[what] = now
        self.counters["catchup_queries"] += 1
        return True

    async def _ask_peers(self, selector: str, what: str) -> list[bytes]:
        """The payloads of the replies to one query (none if it failed: that only means nobody answered)."""
        try:
            return [payload for _, payload in await self.transport.query(selector, timeout=QUERY_TIMEOUT_S)]
        except Exception as e:  # noqa: BLE001
            log.info("%s.recovery_failed selector=%s error=%s", what, selector, e)
            return []

    async def _recover_mission_from_peers(self) -> None:
        for payload in await self._ask_peers(self.keys.mission(), "mission"):
            self._on_mission(self.keys.mission(), payload)

    async def _recover_constraints_from(self, vehicle: int) -> None:
        for payload in await self._ask_peers(self.keys.constraints(vehicle), "constraints"):
            self._merge_constraints(vehicle, payload)

    def _merge_constraints(self, vehicle: int, payload: bytes) -> int:
        """Take the zones of a peer's ConstraintSet that apply to our mission; how many were new."""
        msg = self._decoded(payload, wire.ConstraintSet, "constraints", vehicle)
        if msg is None or self.beliefs.mission is None or msg.revision != self.beliefs.revision:
            return 0
        taken = 0
        peer = f"vehicle-{vehicle}"
        for envelope in msg.commands:
            try:
                verified = self.verifier.authentic(envelope)
            except PeerProtocolError as e:
                self._refuse("constraints", peer, getattr(e, "reason", None) or "malformed", e, logged=True)
                continue  # the verifier logged why
            cmd = verified.message
            if not isinstance(cmd, wire.Command) or cmd.kind not in CONSTRAINT_KINDS:
                self._refuse("constraints", peer, "wrong_type", f"relayed a {cmd.TYPE} that is not a zone command")
                continue
            if not self._addressed(cmd):
                self._refuse("constraints", peer, "not_addressed",
                             f"relayed a {cmd.kind} for vehicle {cmd.target_vehicle}, this is vehicle {self.vid}")
                continue
            problem = self._revision_problem(cmd)
            if problem is not None:
                self._refuse("constraints", peer, "wrong_revision", f"relayed a {cmd.kind} {problem}")
                continue
            if self._mission_issued_at is not None and cmd.issued_at < self._mission_issued_at:
                log.info("constraints.stale peer=%d id=%s: signed before the mission it was relayed for",
                         vehicle, cmd.args.get("id"))
                continue
            try:
                taken += self._take_constraint(cmd, envelope, verified.digest, source=peer)
            except MissionError as e:
                self._refuse("constraints", peer, "invalid", e)
        return taken

    def _addressed(self, cmd: wire.Command) -> bool:
        return cmd.target_vehicle == "all" or cmd.target_vehicle == self.vid

    def _mission_signed_at(self, envelope: bytes | None) -> float | None:
        """When the GCS signed the mission in ``envelope`` (None for a mission preloaded from a file)."""
        if envelope is None:
            return None
        try:
            msg = wire.decode_envelope(envelope).message
        except PeerProtocolError:
            return None
        return msg.issued_at if isinstance(msg, wire.MissionOffer) else None

    def constraint_ids(self) -> list[str]:
        """The ids of the zones added in flight that are in force, in the order they were added."""
        return self.zone_commands.ids()
