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
converge on the same zones whatever order the commands reached them in. Queries
are rate-limited per peer.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
from typing import TYPE_CHECKING, Any

from agentd import wire
from agentd.daemon.perceptions import ZonesLifted
from agentd.errors import MissionError, PeerProtocolError
from agentd.model.template import parse_no_fly_zone, parse_threat, parse_zone_id

if TYPE_CHECKING:
    from agentd.daemon.agent import Agent

log = logging.getLogger("agentd.agent")

ADD_KINDS = ("nfz_add", "threat_add")
CONSTRAINT_KINDS = ("nfz_add", "threat_add", "nfz_remove", "threat_remove")
QUERY_INTERVAL_S = 2.0  # wall seconds between two catch-up queries to the same peer
QUERY_TIMEOUT_S = 1.0


def active_zones(entries: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    """The zones in force: per (``nfz`` | ``threat``, id), the latest add or remove decides.

    "Latest" is the GCS's (``issued_at``, ``revision``); an add beats a remove
    signed at the same instant (the safe side). Any order of arrival gives the
    same answer, so vehicles holding the same set fly the same zones.
    """
    latest: dict[tuple[str, str], tuple[tuple[float, int, bool], dict[str, Any]]] = {}
    for e in entries:
        kind, args = e.get("kind"), e.get("args") or {}
        if kind not in CONSTRAINT_KINDS or not isinstance(args.get("id"), str):
            continue
        key = (kind.split("_")[0], args["id"])
        order = (float(e.get("issued_at", 0.0)), int(e.get("revision", 0)), kind in ADD_KINDS)
        if key not in latest or order > latest[key][0]:
            latest[key] = (order, e)
    return {key: e for key, (_, e) in latest.items() if e["kind"] in ADD_KINDS}


def constraint_digest(digests: list[str]) -> str:
    """The digest of a zone set as ``state`` carries it: "" for none, else 16 hex of SHA-256."""
    if not digests:
        return ""
    return hashlib.sha256("\n".join(sorted(digests)).encode()).hexdigest()[: wire.DIGEST_HEX]


class Catchup:
    """The agent's catch-up behaviour (a mixin of ``Agent``)."""

    def _held_digests(self: "Agent") -> list[str]:
        return [c["digest"] for c in self._constraints if isinstance(c.get("digest"), str)]

    def constraints_digest(self: "Agent") -> str:
        return constraint_digest(self._held_digests())

    def _take_constraint(self: "Agent", cmd: wire.Command, envelope: bytes, digest: str, source: str) -> bool:
        """Take a signed zone command once (MissionError when it does not apply); False if already held."""
        if digest in self._held_digests():
            return False
        self._check_zone_command(cmd.kind, cmd.args)
        self._constraints.append({"kind": cmd.kind, "args": cmd.args, "envelope": envelope.hex(), "digest": digest,
                                  "issued_at": cmd.issued_at, "revision": cmd.revision})
        self.store.save_constraints(self.beliefs.revision, self._constraints)
        if source != "gcs":
            log.info("constraint.recovered from=%s kind=%s id=%s", source, cmd.kind, cmd.args.get("id"))
        self._apply_zones()
        return True

    def _resume_constraints(self: "Agent", entries: list[dict[str, Any]]) -> None:
        """Re-take the zone commands kept in the state dir (unreadable ones are logged and skipped)."""
        for e in entries:
            try:
                kind, args = e.get("kind"), e.get("args")
                if kind not in CONSTRAINT_KINDS or not isinstance(args, dict):
                    raise MissionError(f"unknown zone command {kind!r}", source="constraints.json")
                if type(e.get("revision", 0)) is not int or type(e.get("issued_at", 0.0)) not in (int, float):
                    raise MissionError("revision and issued_at must be numbers", source="constraints.json")
                self._check_zone_command(kind, args)
                self._constraints.append(e)
            except MissionError as err:
                log.error("store.constraint_unreadable error=%s", err)
        self._apply_zones()

    def _check_zone_command(self: "Agent", kind: str, args: dict[str, Any]) -> None:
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
        if (kind.split("_")[0], zid) in self._template_zones:
            raise MissionError(f"{zid!r} is a zone of the mission template: zones added or removed in flight need "
                               "their own ids (a template zone changes with a new mission revision)",
                               source=source, path="id")

    def _apply_zones(self: "Agent") -> None:
        """Bring the beliefs to the zones in force: lift the removed (or redefined) ones, add the new ones."""
        wanted = active_zones(self._constraints)
        lifted = [key for key, e in self._applied.items() if wanted.get(key) is not e]
        if lifted:
            self.queue.put_nowait(ZonesLifted(no_fly_zones=frozenset(z for k, z in lifted if k == "nfz"),
                                              threats=frozenset(z for k, z in lifted if k == "threat")))
            for key in lifted:
                del self._applied[key]
                log.info("constraint.lifted kind=%s id=%s", *key)
        for key, e in wanted.items():
            if key not in self._applied:
                self._add_constraint(e["kind"], e["args"])
                self._applied[key] = e

    def _on_constraints_query(self: "Agent", key: str, payload: bytes | None) -> bytes | None:
        if self.beliefs.mission is None:
            return None
        held = tuple(bytes.fromhex(c["envelope"]) for c in self._constraints if isinstance(c.get("envelope"), str))
        return wire.encode(wire.ConstraintSet(vehicle=self.vid, revision=self.beliefs.revision,
                                              commands=held[: wire.MAX_CONSTRAINTS]))

    def _catch_up(self: "Agent", peer: wire.VehicleState) -> None:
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

    def _may_query(self: "Agent", what: str) -> bool:
        now = asyncio.get_running_loop().time()
        if now - self._last_catchup.get(what, -QUERY_INTERVAL_S) < QUERY_INTERVAL_S:
            return False
        self._last_catchup[what] = now
        self.counters["catchup_queries"] += 1
        return True

    async def _ask_peers(self: "Agent", selector: str, what: str) -> list[bytes]:
        """The payloads of the replies to one query (none if it failed: that only means nobody answered)."""
        try:
            return [payload for _, payload in await self.transport.query(selector, timeout=QUERY_TIMEOUT_S)]
        except Exception as e:  # noqa: BLE001
            log.info("%s.recovery_failed selector=%s error=%s", what, selector, e)
            return []

    async def _recover_mission_from_peers(self: "Agent") -> None:
        for payload in await self._ask_peers(self.keys.mission(), "mission"):
            self._on_mission(self.keys.mission(), payload)

    async def _recover_constraints_from(self: "Agent", vehicle: int) -> None:
        for payload in await self._ask_peers(self.keys.constraints(vehicle), "constraints"):
            self._merge_constraints(vehicle, payload)

    def _merge_constraints(self: "Agent", vehicle: int, payload: bytes) -> int:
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

    def _addressed(self: "Agent", cmd: wire.Command) -> bool:
        return cmd.target_vehicle == "all" or cmd.target_vehicle == self.vid

    def _mission_signed_at(self: "Agent", envelope: bytes | None) -> float | None:
        """When the GCS signed the mission in ``envelope`` (None for a mission preloaded from a file)."""
        if envelope is None:
            return None
        try:
            msg = wire.decode_envelope(envelope).message
        except PeerProtocolError:
            return None
        return msg.issued_at if isinstance(msg, wire.MissionOffer) else None

    def constraint_ids(self: "Agent") -> list[Any]:
        """The ids of the zones added in flight that are in force, in the order they were added."""
        return [e["args"]["id"] for e in active_zones(self._constraints).values()]
