"""The zone commands a vehicle took in flight for the mission it flies: the catch-up state, as one component.

A zone command is a GCS-signed ``nfz_add``, ``threat_add``, ``nfz_remove`` or
``threat_remove``. ``ZoneCommands`` holds the ones taken for the current
mission revision (a grow-only set: a command is taken once, by its envelope's
digest), which of them are in the beliefs (``applied``), and the mission
template's own zones, which no command may add or lift. It decides nothing
about trust: the handlers (``inbound.py``, ``catchup.py``) verify a command
before they ``add`` it. The state dir keeps ``entries()``; a peer's query gets
``envelopes()``; ``reconcile()`` says what to lift from and add to the beliefs
so that they hold exactly the zones in force.

The zones in force are a function of the set alone (``active_zones``: per zone,
the latest command decides), so two vehicles holding the same set fly the same
zones whatever order the commands reached them in.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar, cast

from agentd import wire
from agentd.errors import MissionError

ADD_KINDS = ("nfz_add", "threat_add")
CONSTRAINT_KINDS = ("nfz_add", "threat_add", "nfz_remove", "threat_remove")

ZoneKind = Literal["nfz_add", "threat_add", "nfz_remove", "threat_remove"]
ZoneKey = tuple[str, str]  # (nfz | threat, zone id)
T = TypeVar("T")


@dataclass(frozen=True, kw_only=True, eq=False)
class ZoneCommand:
    """One signed zone command as taken: what the GCS said, when, and the envelope that proves it.

    ``args`` are the command's arguments exactly as signed (``id`` and, for an
    add, ``polygon`` and a threat's ``penalty``): the beliefs get them parsed,
    the state dir gets them as they are. ``envelope`` and ``digest`` are None
    only for an entry resumed from a state dir that did not keep them (it is
    then neither served to peers nor part of the digest).
    """

    kind: ZoneKind
    args: Mapping[str, Any]
    issued_at: float = 0.0
    revision: int = 0
    envelope: bytes | None = None
    digest: str | None = None

    @property
    def zone_id(self) -> str:
        return cast(str, self.args["id"])

    @property
    def key(self) -> ZoneKey:
        return (self.kind.split("_")[0], self.zone_id)

    @property
    def adds(self) -> bool:
        return self.kind in ADD_KINDS

    @classmethod
    def signed(cls, cmd: wire.Command, envelope: bytes, digest: str) -> ZoneCommand:
        """A verified GCS command (its kind one of ``CONSTRAINT_KINDS``) with its envelope."""
        if cmd.kind not in CONSTRAINT_KINDS:
            raise MissionError(f"{cmd.kind!r} is not a zone command", source=f"{cmd.kind} command")
        return cls(kind=cast(ZoneKind, cmd.kind), args=cmd.args, issued_at=cmd.issued_at, revision=cmd.revision,
                   envelope=bytes(envelope), digest=digest)

    @classmethod
    def from_entry(cls, e: Mapping[str, Any]) -> ZoneCommand:
        """One entry of the state dir's ``constraints.json`` (MissionError when it is not one)."""
        kind, args = e.get("kind"), e.get("args")
        if kind not in CONSTRAINT_KINDS or not isinstance(args, dict):
            raise MissionError(f"unknown zone command {kind!r}", source="constraints.json")
        if not isinstance(args.get("id"), str):
            raise MissionError("a zone command needs a string id", source="constraints.json", path="args.id")
        revision, issued_at = e.get("revision", 0), e.get("issued_at", 0.0)
        if type(revision) is not int or type(issued_at) not in (int, float):
            raise MissionError("revision and issued_at must be numbers", source="constraints.json")
        envelope, digest = e.get("envelope"), e.get("digest")
        try:
            raw = bytes.fromhex(envelope) if isinstance(envelope, str) else None
        except ValueError as err:
            raise MissionError(f"the envelope is not hex: {err}", source="constraints.json") from err
        return cls(kind=kind, args=args, issued_at=float(issued_at), revision=revision, envelope=raw,
                   digest=digest if isinstance(digest, str) else None)

    def entry(self) -> dict[str, Any]:
        """The state dir's form (the keys the daemon has always written)."""
        out: dict[str, Any] = {"kind": self.kind, "args": dict(self.args)}
        if self.envelope is not None:
            out["envelope"] = self.envelope.hex()
        if self.digest is not None:
            out["digest"] = self.digest
        out["issued_at"] = self.issued_at
        out["revision"] = self.revision
        return out


def _latest(items: Iterable[T], view: Callable[[T], tuple[str, Any, float, int] | None]) -> dict[ZoneKey, T]:
    """Per zone, the item whose command is latest, kept only if it adds (the rule of ``active_zones``)."""
    latest: dict[ZoneKey, tuple[tuple[float, int, bool], T]] = {}
    for item in items:
        seen = view(item)
        if seen is None:
            continue
        kind, zid, issued_at, revision = seen
        if kind not in CONSTRAINT_KINDS or not isinstance(zid, str):
            continue
        key = (kind.split("_")[0], zid)
        order = (float(issued_at), int(revision), kind in ADD_KINDS)
        if key not in latest or order > latest[key][0]:
            latest[key] = (order, item)
    return {key: item for key, (order, item) in latest.items() if order[2]}


def _entry_view(e: Mapping[str, Any]) -> tuple[str, Any, float, int]:
    return (e.get("kind"), (e.get("args") or {}).get("id"), e.get("issued_at", 0.0), e.get("revision", 0))  # type: ignore[return-value]


def active_zones(entries: list[dict[str, Any]]) -> dict[ZoneKey, dict[str, Any]]:
    """The zones in force among state-dir-shaped entries: per (``nfz`` | ``threat``, id), the latest add or remove decides.

    "Latest" is the GCS's (``issued_at``, ``revision``); an add beats a remove
    signed at the same instant (the safe side). Any order of arrival gives the
    same answer, so vehicles holding the same set fly the same zones.
    """
    return _latest(entries, _entry_view)


def constraint_digest(digests: list[str]) -> str:
    """The digest of a zone set as ``state`` carries it: "" for none, else 16 hex of SHA-256."""
    if not digests:
        return ""
    return hashlib.sha256("\n".join(sorted(digests)).encode()).hexdigest()[: wire.DIGEST_HEX]


class ZoneCommands:
    """The zone commands taken for the mission flown, which of them the beliefs hold, and the template's zones."""

    def __init__(self, template: Iterable[ZoneKey] = ()) -> None:
        self.template: frozenset[ZoneKey] = frozenset(template)
        self._commands: list[ZoneCommand] = []
        self._applied: dict[ZoneKey, ZoneCommand] = {}

    def reset(self, template: Iterable[ZoneKey]) -> None:
        """A new mission: the zones added in flight belonged to the previous one."""
        self.template = frozenset(template)
        self._commands, self._applied = [], {}

    @property
    def commands(self) -> tuple[ZoneCommand, ...]:
        """Every command taken, in the order taken."""
        return tuple(self._commands)

    @property
    def applied(self) -> Mapping[ZoneKey, ZoneCommand]:
        """Per zone in the beliefs, the add that put it there."""
        return dict(self._applied)

    def __len__(self) -> int:
        return len(self._commands)

    def is_template(self, key: ZoneKey) -> bool:
        return key in self.template

    def digests(self) -> list[str]:
        return [c.digest for c in self._commands if c.digest is not None]

    def holds(self, digest: str) -> bool:
        return digest in self.digests()

    def digest(self) -> str:
        """What ``state`` carries: peers with the same set have the same digest."""
        return constraint_digest(self.digests())

    def add(self, command: ZoneCommand) -> bool:
        """Take ``command`` unless it is held already (same digest); whether it was new."""
        if command.digest is not None and self.holds(command.digest):
            return False
        self._commands.append(command)
        return True

    def entries(self) -> list[dict[str, Any]]:
        """What the state dir keeps."""
        return [c.entry() for c in self._commands]

    def envelopes(self) -> tuple[bytes, ...]:
        """The signed envelopes, in the order taken: what a peer's constraints query is answered with."""
        return tuple(c.envelope for c in self._commands if c.envelope is not None)

    def in_force(self) -> dict[ZoneKey, ZoneCommand]:
        """Per zone in force, the add that decides it."""
        return _latest(self._commands, lambda c: (c.kind, c.args.get("id"), c.issued_at, c.revision))

    def ids(self) -> list[str]:
        """The ids of the zones in force, in the order their deciding commands were taken."""
        return [c.zone_id for c in self.in_force().values()]

    def reconcile(self) -> tuple[list[ZoneKey], list[ZoneCommand]]:
        """Bring ``applied`` to the zones in force: (zones to lift from the beliefs, adds to put in), in that order.

        A zone whose deciding add changed (redefined by a later add) is lifted and added again.
        """
        wanted = self.in_force()
        lifted = [key for key, c in self._applied.items() if wanted.get(key) is not c]
        for key in lifted:
            del self._applied[key]
        added = [c for key, c in wanted.items() if key not in self._applied]
        for c in added:
            self._applied[c.key] = c
        return lifted, added
