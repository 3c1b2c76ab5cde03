"""The wire format: self-validating message dataclasses and their msgpack codec.

Theory of operation. Every payload on the fleet network is one msgpack map, the
*envelope*::

    {"v": 1, "type": "<type>", "from": <sender>, "body": {<fields>}}

Signed GCS messages (``mission``, ``command``) add ``"sig"`` (64 bytes, Ed25519)
and ``"key"`` (the signer's key id); the signature covers the canonical msgpack
of ``[type, body]`` (see :func:`canonical`) and is checked by
:class:`agentd.security.Verifier`, never here. :func:`decode` refuses those
types, so a mission can not slip in without its signature check. A vehicle's
own messages (:data:`PEER_SIGNED_TYPES`) carry the same two fields, signed with
the vehicle's key, when the mission lists vehicle keys; receivers check them
with :class:`agentd.security.PeerKeys`.

Decoding is strict: not msgpack, wrong schema version, unknown type, a missing,
extra or wrongly typed field, a non-finite number, a sender that disagrees with
the body, or a payload over :data:`MAX_PAYLOAD` all raise
:class:`MessageRejected` (a :class:`PeerProtocolError`) whose ``reason`` is a
short code for counters and whose text says what was wrong. Nothing else ever
escapes :func:`decode`.

Units: times are mission seconds on the fleet clock (``issued_at``: UNIX
seconds at the GCS), positions metres east/north of the mission origin,
altitudes metres, fuel in the mission's fuel units.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, Literal, Mapping

import msgpack  # type: ignore[import-untyped]

from agentd.errors import PeerProtocolError

SCHEMA_VERSION = 1
MAX_PAYLOAD = 256 * 1024  # bytes; larger payloads are rejected before unpacking

STATE_PERIOD_S = 0.5  # wall seconds between a vehicle's states (DaemonConfig.state_period_s), in a fleet of up to 8
# Peer states a second one daemon hears at most: a larger fleet stretches every vehicle's state period to keep
# its peers' states within it. The vehicles share one radio channel, whose load grows with the square of the
# fleet (every state goes to every peer, tagged for each): 16 vehicles at 2 Hz made 480 state deliveries a
# second of ~950 bytes (3.6 Mbit/s), and states were two thirds of a daemon's inbound work. A state is the
# fleet's position report and link probe: at about 1 Hz it still lands several times per decision epoch.
STATE_RATE_BUDGET = 14.0


def state_period_s(vehicles: int, base: float = STATE_PERIOD_S) -> float:
    """Wall seconds between one vehicle's states in a fleet of ``vehicles``: ``base``, or longer when the
    ``vehicles - 1`` peers' states would exceed :data:`STATE_RATE_BUDGET` a second (16 vehicles: 1.07 s)."""
    return max(base, (vehicles - 1) / STATE_RATE_BUDGET)

MAX_ID = 128  # characters in a target id, mode, intention or sender name
MAX_ITINERARY = 512  # visits in one proposal
MAX_DEPTH = 32  # nesting of free-form maps (mission, args, status)
MAX_CONSTRAINTS = 256  # signed commands in one constraint set
MAX_TIME_S = 1e11  # |mission seconds| in any time field: past it a time is garbage, not a clock. A fleet on UTC
# (--clock-epoch 0, docs/DEPLOY.md) has mission time = UNIX time (1.8e9 s in 2026), times its speedup
MAX_ROUND = 1_000  # negotiation rounds in one epoch (the template allows at most 50 + the commit round)
MAX_COORD_M = 1e7  # |east|, |north| of a reported position (templates are bounded to 100 km)
DIGEST_HEX = 16  # characters of a constraint-set digest
COMMAND_KINDS = ("threat_add", "nfz_add", "threat_remove", "nfz_remove", "rtl", "hold", "resume", "goal")
SIGNED_TYPES = frozenset({"mission", "command"})
# A vehicle's own messages may carry its signature (the mission lists its key: agentd.security.PeerKeys checks it)
PEER_SIGNED_TYPES = frozenset({"proposal", "observation", "state", "status_reply", "constraints"})
_FLEET = re.compile(r"^[A-Za-z0-9_-]{1,64}$")  # as agentd.transport.keys.check_fleet


class MessageRejected(PeerProtocolError):
    """A received message was dropped; ``reason`` is a short code for counters."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        self.detail = detail
        super().__init__(f"{reason}: {detail}")


# --- field checks (raise ValueError; the codec turns them into MessageRejected) ---


def _int(name: str, v: Any, lo: int = 0) -> int:
    if type(v) is not int:
        raise ValueError(f"{name} must be an integer, got {type(v).__name__}")
    if v < lo:
        raise ValueError(f"{name} must be >= {lo}, got {v}")
    return v


def _num(name: str, v: Any) -> float:
    if type(v) not in (int, float):
        raise ValueError(f"{name} must be a number, got {type(v).__name__}")
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v}")
    return float(v)


def _time(name: str, v: Any, lo: float = -MAX_TIME_S) -> float:
    """A finite time in mission seconds within [lo, MAX_TIME_S]."""
    x = _num(name, v)
    if not lo <= x <= MAX_TIME_S:
        raise ValueError(f"{name} must be in [{lo:g}, {MAX_TIME_S:g}] mission seconds, got {x:g}")
    return x


def _str(name: str, v: Any) -> str:
    if type(v) is not str:
        raise ValueError(f"{name} must be a string, got {type(v).__name__}")
    if not 0 < len(v) <= MAX_ID:
        raise ValueError(f"{name} must have 1..{MAX_ID} characters, got {len(v)}")
    return v


def _opt_str(name: str, v: Any) -> str | None:
    return None if v is None else _str(name, v)


def _plain(name: str, v: Any, depth: int = 0) -> Any:
    """Check a free-form value: maps with string keys, lists, scalars, finite floats."""
    if depth > MAX_DEPTH:
        raise ValueError(f"{name} is nested deeper than {MAX_DEPTH}")
    if v is None or type(v) in (bool, int, str, bytes):
        return v
    if type(v) is float:
        return _num(name, v)
    if type(v) in (list, tuple):
        return [_plain(f"{name}[{i}]", x, depth + 1) for i, x in enumerate(v)]
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            if type(k) is not str:
                raise ValueError(f"{name} has a non-string key {k!r}")
            out[k] = _plain(f"{name}.{k}", x, depth + 1)
        return out
    raise ValueError(f"{name} holds a {type(v).__name__}, not plain data")


def _map(name: str, v: Any) -> dict[str, Any]:
    if not isinstance(v, Mapping):
        raise ValueError(f"{name} must be a map, got {type(v).__name__}")
    out: dict[str, Any] = _plain(name, v)
    return out


def _digest(name: str, v: Any) -> str:
    if type(v) is not str or (v and (len(v) != DIGEST_HEX or v.strip("0123456789abcdef"))):
        raise ValueError(f"{name} must be empty or {DIGEST_HEX} lowercase hex digits, got {v!r}")
    return v


def _fleet(v: Any) -> str:
    if type(v) is not str or not _FLEET.match(v):
        raise ValueError(f"fleet must be 1..64 characters of [A-Za-z0-9_-], got {_short(v)}")
    return v


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _sender(v: Any) -> int | str:
    if type(v) is int:
        return _int("from", v)
    return _str("from", v)


MAX_ECHO = 64  # peers echoed in one state
KX_BYTES = 32  # a state's link key (X25519 public key)
TAG_BYTES = 16  # one recipient's tag in an envelope's ``tags`` (keyed BLAKE2b)
MAX_TAGS = 64  # recipients tagged in one envelope (as MAX_ECHO: the peers one vehicle hears)
_PAIRS = (tuple, list)
_NUMBERS = (int, float)  # exactly: a bool is not a number on the wire


def _echo_in(v: Any) -> tuple[tuple[int, float, float], ...]:
    if not isinstance(v, (tuple, list)) or len(v) > MAX_ECHO:
        raise ValueError(f"echo must be a list of at most {MAX_ECHO} [vehicle, t, held] triples")
    # Every peer's state carries up to a fleet's worth of triples, 2 Hz from each peer: check the usual,
    # valid case without building a name per number; anything else takes the loop below, which names it.
    if all(type(e) in _PAIRS and len(e) == 3 and type(e[0]) is int and e[0] >= 0 and type(e[1]) in _NUMBERS
           and type(e[2]) in _NUMBERS and math.isfinite(e[1]) and math.isfinite(e[2]) and e[2] >= 0 for e in v):
        return tuple((e[0], float(e[1]), float(e[2])) for e in v)
    out = []
    for i, e in enumerate(v):
        if not isinstance(e, (tuple, list)) or len(e) != 3:
            raise ValueError(f"echo[{i}] must be a [vehicle, t, held] triple")
        held = _num(f"echo[{i}].held", e[2])
        if held < 0:
            raise ValueError(f"echo[{i}].held must be >= 0, got {held}")
        out.append((_int(f"echo[{i}].vehicle", e[0]), _num(f"echo[{i}].t", e[1]), held))
    return tuple(out)


MAX_SEEN = 500  # targets in one state's ``seen`` (a mission's most: agentd.model.bounds.MAX_TARGETS)
MAX_STEP = 2**40  # a step number past this is garbage (steps are seconds or more: 35,000 years)


def _seen_in(v: Any) -> tuple[int, ...]:
    if not isinstance(v, (tuple, list)) or len(v) > MAX_SEEN:
        raise ValueError(f"seen must be a list of at most {MAX_SEEN} steps")
    bad = next((i for i, x in enumerate(v) if type(x) is not int or not 0 <= x <= MAX_STEP), None)
    if bad is not None:
        raise ValueError(f"seen[{bad}] must be a step from 0 to {MAX_STEP}, got {v[bad]!r}")
    return tuple(v)


def _set(obj: object, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


# --- messages ---


@dataclass(frozen=True, kw_only=True)
class Visit:
    """One stop of an itinerary: ``target`` reached at ``eta`` mission seconds."""

    target: str
    eta: float

    def __post_init__(self) -> None:
        _str("visit.target", self.target)
        _set(self, "eta", _time("visit.eta", self.eta, lo=0.0))  # mission time never runs before 0


@dataclass(frozen=True, kw_only=True)
class Proposal:
    """A DSA proposal of one vehicle for one (epoch, round)."""

    TYPE: ClassVar[str] = "proposal"
    vehicle: int
    epoch: int
    round: int
    revision: int
    committed: str | None
    itinerary: tuple[Visit, ...]
    utility: float
    sent_at: float
    taking: bool = False  # patrol: the first visit is being taken as a new commitment this epoch
    plan: int | None = None  # patrol: digest of the inputs of the plan the sender flies (32 bits)

    def __post_init__(self) -> None:
        if not isinstance(self.taking, bool):
            raise ValueError(f"taking must be a boolean, got {type(self.taking).__name__}")
        if self.plan is not None and _int("plan", self.plan) >= 1 << 32:
            raise ValueError(f"plan must be a 32-bit digest, got {self.plan}")
        _int("vehicle", self.vehicle)
        _int("epoch", self.epoch)
        _int("round", self.round)
        if self.round > MAX_ROUND:
            raise ValueError(f"round must be <= {MAX_ROUND}, got {self.round}")
        _int("revision", self.revision)
        _opt_str("committed", self.committed)
        if not isinstance(self.itinerary, (tuple, list)):
            raise ValueError(f"itinerary must be a sequence, got {type(self.itinerary).__name__}")
        if len(self.itinerary) > MAX_ITINERARY:
            raise ValueError(f"itinerary has {len(self.itinerary)} visits, at most {MAX_ITINERARY}")
        for i, visit in enumerate(self.itinerary):
            if not isinstance(visit, Visit):
                raise ValueError(f"itinerary[{i}] must be a Visit, got {type(visit).__name__}")
        _set(self, "itinerary", tuple(self.itinerary))
        _set(self, "utility", _num("utility", self.utility))
        _set(self, "sent_at", _time("sent_at", self.sent_at))


@dataclass(frozen=True, kw_only=True)
class Observation:
    """``vehicle`` completed an observation of ``target`` at mission time ``t``."""

    TYPE: ClassVar[str] = "observation"
    vehicle: int
    target: str
    t: float
    seq: int

    def __post_init__(self) -> None:
        _int("vehicle", self.vehicle)
        _str("target", self.target)
        _set(self, "t", _time("t", self.t))
        _int("seq", self.seq)


@dataclass(frozen=True, kw_only=True)
class VehicleState:
    """Periodic state of one vehicle (position in metres east/north of the origin)."""

    TYPE: ClassVar[str] = "state"
    vehicle: int
    t: float
    position: tuple[float, float]
    alt: float
    fuel: float
    mode: str
    intention: str
    committed: str | None
    epoch: int
    revision: int | None  # the mission revision flown; None while the vehicle has no mission
    constraints: str  # digest of the zones added in flight to that revision ("" when none)
    # Per peer (vehicle, its last state's t, seconds we held it): the peer gets its round trip (daemon/links.py).
    echo: tuple[tuple[int, float, float], ...] = ()
    # Flying home (recalled, low fuel): out of the patrol though the autopilot flies a mission (the path home
    # around the zones) rather than its RTL mode.
    home_bound: bool = False
    # Each target's last observation (step) the sender knows of, in the mission's target order, 0 for none: a
    # vehicle takes the later of its own and its peers', so the halves of a healed cut plan from equal knowledge.
    seen: tuple[int, ...] = ()
    # Identity on: the sender's link key (X25519 public, 32 bytes) for this process's life. The state's signature
    # vouches for it; each pair of vehicles derives a shared key from theirs and tags its messages with it beside
    # the signature, so a peer checks a tag instead of the signature (agentd.security.LinkKeys). None with identity off.
    kx: bytes | None = None

    def __post_init__(self) -> None:
        _int("vehicle", self.vehicle)
        _set(self, "t", _time("t", self.t))
        _set(self, "echo", _echo_in(self.echo))
        _set(self, "seen", _seen_in(self.seen))
        if self.kx is not None and (type(self.kx) is not bytes or len(self.kx) != KX_BYTES):
            raise ValueError(f"kx must be {KX_BYTES} bytes (an X25519 public key) or nil")
        if not isinstance(self.home_bound, bool):
            raise ValueError(f"home_bound must be a boolean, got {self.home_bound!r}")
        if self.revision is not None:
            _int("revision", self.revision)
        _digest("constraints", self.constraints)
        if not isinstance(self.position, (tuple, list)) or len(self.position) != 2:
            raise ValueError("position must be a pair (east, north)")
        east, north = _num("position.east", self.position[0]), _num("position.north", self.position[1])
        if max(abs(east), abs(north)) > MAX_COORD_M:
            raise ValueError(f"position must be within {MAX_COORD_M:g} m of the origin, got ({east:g}, {north:g})")
        _set(self, "position", (east, north))
        _set(self, "alt", _num("alt", self.alt))
        _set(self, "fuel", _num("fuel", self.fuel))
        _str("mode", self.mode)
        _str("intention", self.intention)
        _opt_str("committed", self.committed)
        _int("epoch", self.epoch)


@dataclass(frozen=True, kw_only=True)
class MissionOffer:
    """A signed mission template (the dict of ``agentd.model.template.mission_to_dict``) for one fleet."""

    TYPE: ClassVar[str] = "mission"
    revision: int
    mission: dict[str, Any]
    issued_at: float
    fleet: str  # the fleet it is signed for: a vehicle of another fleet refuses it (one key may serve several)

    def __post_init__(self) -> None:
        _int("revision", self.revision)
        _fleet(self.fleet)
        _set(self, "mission", _map("mission", self.mission))
        _set(self, "issued_at", _num("issued_at", self.issued_at))


@dataclass(frozen=True, kw_only=True)
class Command:
    """A signed operator command to one vehicle or to ``"all"`` of one fleet, optionally of one mission revision."""

    TYPE: ClassVar[str] = "command"
    revision: int
    target_vehicle: int | Literal["all"]
    kind: str
    args: dict[str, Any]
    issued_at: float
    fleet: str  # the fleet it is signed for: a vehicle of another fleet refuses it
    mission_revision: int | None  # the mission revision it applies to; None: whichever the vehicle flies

    def __post_init__(self) -> None:
        _int("revision", self.revision)
        _fleet(self.fleet)
        if self.mission_revision is not None:
            _int("mission_revision", self.mission_revision)
        if self.target_vehicle != "all" and (type(self.target_vehicle) is not int or self.target_vehicle < 0):
            raise ValueError(f"target_vehicle must be a vehicle id or 'all', got {self.target_vehicle!r}")
        if self.kind not in COMMAND_KINDS:
            raise ValueError(f"kind must be one of {', '.join(COMMAND_KINDS)}, got {self.kind!r}")
        _set(self, "args", _map("args", self.args))
        _set(self, "issued_at", _num("issued_at", self.issued_at))


@dataclass(frozen=True, kw_only=True)
class StatusQuery:
    """A request for a vehicle's status (the body is empty)."""

    TYPE: ClassVar[str] = "status_query"


@dataclass(frozen=True, kw_only=True)
class StatusReply:
    """A vehicle's answer to a status query; ``status`` is free-form plain data."""

    TYPE: ClassVar[str] = "status_reply"
    vehicle: int
    t: float
    status: dict[str, Any]

    def __post_init__(self) -> None:
        _int("vehicle", self.vehicle)
        _set(self, "t", _time("t", self.t))
        _set(self, "status", _map("status", self.status))


@dataclass(frozen=True, kw_only=True)
class ConstraintSet:
    """A vehicle's answer on ``v/<id>/constraints``: the signed commands that added zones to ``revision``.

    Each entry is a GCS ``command`` envelope exactly as the vehicle received it;
    the asker checks every signature itself, so a peer can withhold but not forge.
    """

    TYPE: ClassVar[str] = "constraints"
    vehicle: int
    revision: int
    commands: tuple[bytes, ...]

    def __post_init__(self) -> None:
        _int("vehicle", self.vehicle)
        _int("revision", self.revision)
        if not isinstance(self.commands, (tuple, list)):
            raise ValueError(f"commands must be a sequence, got {type(self.commands).__name__}")
        if len(self.commands) > MAX_CONSTRAINTS:
            raise ValueError(f"commands has {len(self.commands)} entries, at most {MAX_CONSTRAINTS}")
        for i, c in enumerate(self.commands):
            if type(c) is not bytes:
                raise ValueError(f"commands[{i}] must be bytes (a signed envelope), got {type(c).__name__}")
        _set(self, "commands", tuple(self.commands))


Message = Proposal | Observation | VehicleState | MissionOffer | Command | StatusQuery | StatusReply | ConstraintSet
SignedMessage = MissionOffer | Command
MESSAGE_TYPES: dict[str, type] = {
    cls.TYPE: cls for cls in (Proposal, Observation, VehicleState, MissionOffer, Command, StatusQuery, StatusReply,
                              ConstraintSet)
}


@dataclass(frozen=True, kw_only=True)
class Envelope:
    """A decoded envelope.

    ``tags``: per recipient vehicle id, a 16-byte tag under the pair's link key (``agentd.security.LinkKeys``)
    over ``tagged_bytes``, when the sender tagged it. ``body``: the body map as received, from which
    ``signed_bytes`` and ``tagged_bytes`` are made when first asked for (most receivers need only one).
    """

    sender: int | str
    message: Message
    sig: bytes | None = None
    key: str | None = None
    tags: Mapping[int, bytes] | None = None
    body: Any = field(default=None, repr=False, compare=False)

    @functools.cached_property
    def signed_bytes(self) -> bytes | None:
        """What the signature covers: :func:`canonical` ``(type, body)`` (None when unsigned)."""
        return canonical(self.message.TYPE, self.body) if self.sig is not None and self.body is not None else None

    @functools.cached_property
    def tagged_bytes(self) -> bytes | None:
        """What each tag covers: msgpack of ``[type, body]``, the body's maps in the order they came (None
        when untagged). The sender packs its body in that order, so no sorting is needed on either side."""
        return tag_bytes(self.message.TYPE, self.body) if self.tags is not None and self.body is not None else None


# --- codec ---


def _to_wire(value: Any) -> Any:
    if isinstance(value, Visit):
        return [value.target, value.eta]
    if isinstance(value, tuple):
        return [_to_wire(v) for v in value]
    return value


def to_body(msg: Message) -> dict[str, Any]:
    """The body map of ``msg`` as it goes on the wire."""
    return {name: _to_wire(getattr(msg, name)) for name in _field_names(type(msg))[0]}


def _visits_in(v: Any) -> tuple[Visit, ...]:
    if type(v) is not list:
        raise ValueError(f"itinerary must be a list, got {type(v).__name__}")
    out = []
    for i, pair in enumerate(v):
        if type(pair) is not list or len(pair) != 2:
            raise ValueError(f"itinerary[{i}] must be a [target, eta] pair")
        out.append(Visit(target=pair[0], eta=pair[1]))
    return tuple(out)


def _pair_in(v: Any) -> tuple[Any, Any]:
    if type(v) is not list or len(v) != 2:
        raise ValueError("position must be an [east, north] pair")
    return (v[0], v[1])


_CONVERT_IN = {"itinerary": _visits_in, "position": _pair_in}


@functools.cache
def _field_names(cls: type) -> tuple[list[str], frozenset[str]]:
    """A message class's wire fields, and those an older sender may leave out (computed once per class)."""
    names = [f.name for f in fields(cls)]
    optional = frozenset(f.name for f in fields(cls) if f.default is not MISSING or f.default_factory is not MISSING)
    return names, optional


def from_body(type_: str, body: Any) -> Message:
    """Build the message of ``type_`` from a received body, or raise MessageRejected."""
    cls = MESSAGE_TYPES.get(type_)
    if cls is None:
        raise MessageRejected("unknown_type", f"unknown message type {type_!r}")
    if not isinstance(body, dict):
        raise MessageRejected("bad_field", f"{type_}: body must be a map")
    names, optional = _field_names(cls)
    missing = [n for n in names if n not in body and n not in optional]  # an older sender may omit optional ones
    extra = sorted(str(k) for k in body if k not in names)
    if missing:
        raise MessageRejected("bad_field", f"{type_}: missing field(s) {', '.join(missing)}")
    if extra:
        raise MessageRejected("bad_field", f"{type_}: unexpected field(s) {', '.join(extra)}")
    try:
        kwargs = {n: _CONVERT_IN[n](body[n]) if n in _CONVERT_IN else body[n] for n in names if n in body}
        message: Message = cls(**kwargs)
        return message
    except (ValueError, TypeError) as e:
        raise MessageRejected("bad_field", f"{type_}: {e}") from None


_LEAVES = frozenset({int, float, str, bytes, bool, type(None)})


def _sort_maps(v: Any) -> Any:
    # Every signed vehicle message goes through here (a state: ~60 values); ``isinstance(v, Mapping)`` is an
    # ABC check costing a microsecond or more each, so the wire's own types are recognised by ``type`` first.
    t = type(v)
    if t in _LEAVES:
        return v
    if t is dict:
        return {k: _sort_maps(v[k]) for k in sorted(v)}
    if t is list or t is tuple:
        return [x if type(x) in _LEAVES else _sort_maps(x) for x in v]
    if isinstance(v, Mapping):
        return {k: _sort_maps(v[k]) for k in sorted(v)}
    if isinstance(v, (list, tuple)):
        return [_sort_maps(x) for x in v]
    return v


def canonical(type_: str, body: Mapping[str, Any]) -> bytes:
    """The bytes a signature covers: msgpack of ``[type, body]``, map keys sorted at every level."""
    data: bytes = msgpack.packb([type_, _sort_maps(body)], use_bin_type=True)
    return data


def tag_bytes(type_: str, body: Mapping[str, Any]) -> bytes:
    """The bytes a link-key tag covers: msgpack of ``[type, body]`` as the body goes on the wire (unsorted)."""
    data: bytes = msgpack.packb([type_, body], use_bin_type=True)
    return data


def default_sender(msg: Message) -> int | str:
    """The ``from`` of a message: its vehicle when it has one, otherwise ``"gcs"``."""
    return getattr(msg, "vehicle", "gcs")


def envelope_bytes(type_: str, body: Mapping[str, Any], sender: int | str, *, sig: bytes | None = None,
                   key: str | None = None, tags: Mapping[int, bytes] | None = None) -> bytes:
    """Pack an envelope map; raise ValueError if it would be over MAX_PAYLOAD."""
    env: dict[str, Any] = {"v": SCHEMA_VERSION, "type": type_, "from": sender, "body": dict(body)}
    if sig is not None:
        env["sig"], env["key"] = sig, key
    if tags:
        env["tags"] = [[vid, tag] for vid, tag in tags.items()]  # a list: msgpack map keys are strings here
    data: bytes = msgpack.packb(env, use_bin_type=True)
    if len(data) > MAX_PAYLOAD:
        raise ValueError(f"{type_} message is {len(data)} bytes, over the {MAX_PAYLOAD}-byte limit")
    return data


def encode(msg: Message, *, sender: int | str | None = None) -> bytes:
    """Encode an unsigned message (signed types go through ``agentd.security.sign``)."""
    if msg.TYPE in SIGNED_TYPES:
        raise ValueError(f"{msg.TYPE} messages must be signed: use agentd.security.sign")
    return envelope_bytes(msg.TYPE, to_body(msg), default_sender(msg) if sender is None else sender)


def decode_envelope(payload: bytes) -> Envelope:
    """Decode any envelope structurally (signatures are not checked here)."""
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MessageRejected("not_msgpack", f"payload must be bytes, got {type(payload).__name__}")
    if len(payload) > MAX_PAYLOAD:
        raise MessageRejected("oversize", f"payload is {len(payload)} bytes, over the {MAX_PAYLOAD}-byte limit")
    try:
        env = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, use_list=True)
    except (ValueError, TypeError, OverflowError, RecursionError, msgpack.UnpackException) as e:
        raise MessageRejected("not_msgpack", f"not a msgpack document ({e or type(e).__name__})") from None
    if not isinstance(env, dict):
        raise MessageRejected("bad_envelope", f"envelope must be a map, got {type(env).__name__}")
    if "v" not in env or type(env["v"]) is not int:
        raise MessageRejected("bad_version", "envelope has no integer schema version 'v'")
    if env["v"] != SCHEMA_VERSION:
        raise MessageRejected("bad_version", f"schema version {env['v']} is not supported (this is {SCHEMA_VERSION})")
    signed = "sig" in env or "key" in env
    tagged = "tags" in env
    expected = {"v", "type", "from", "body"} | ({"sig", "key"} if signed else set()) | ({"tags"} if tagged else set())
    if set(env) != expected:
        missing = sorted(expected - set(env))
        extra = sorted(str(k) for k in set(env) - expected)
        raise MessageRejected("bad_envelope", f"envelope fields: missing {missing}, unexpected {extra}")
    type_ = env["type"]
    if type(type_) is not str:
        raise MessageRejected("unknown_type", "envelope 'type' must be a string")
    try:
        sender = _sender(env["from"])
    except ValueError as e:
        raise MessageRejected("bad_envelope", str(e)) from None
    message = from_body(type_, env["body"])
    if hasattr(message, "vehicle") and message.vehicle != sender:
        raise MessageRejected("sender_mismatch", f"{type_} from {sender!r} claims vehicle {message.vehicle}")
    tags = _tags_in(type_, env["tags"]) if tagged else None
    if not signed:
        return Envelope(sender=sender, message=message, tags=tags, body=env["body"] if tagged else None)
    if type_ not in SIGNED_TYPES | PEER_SIGNED_TYPES:
        raise MessageRejected("bad_envelope", f"{type_} messages are not signed, yet this one carries a signature")
    sig, key = env["sig"], env["key"]
    if type(sig) is not bytes or len(sig) != 64:
        raise MessageRejected("bad_envelope", "sig must be 64 bytes")
    try:
        key = _str("key", key)
    except ValueError as e:
        raise MessageRejected("bad_envelope", str(e)) from None
    return Envelope(sender=sender, message=message, sig=sig, key=key, tags=tags, body=env["body"])


def _tags_in(type_: str, tags: Any) -> dict[int, bytes]:
    """An envelope's ``tags``: 1 to MAX_TAGS ``[vehicle id, TAG_BYTES-byte tag]`` pairs, distinct ids, on a
    vehicle's message."""
    if type_ not in PEER_SIGNED_TYPES:
        raise MessageRejected("bad_envelope", f"{type_} messages are not tagged, yet this one carries tags")
    if type(tags) is not list or not 0 < len(tags) <= MAX_TAGS:
        raise MessageRejected("bad_envelope", f"tags must be a list of 1 to {MAX_TAGS} [vehicle, tag] pairs")
    out: dict[int, bytes] = {}
    for i, pair in enumerate(tags):
        if (type(pair) is not list or len(pair) != 2 or type(pair[0]) is not int or pair[0] < 0
                or type(pair[1]) is not bytes or len(pair[1]) != TAG_BYTES):
            raise MessageRejected("bad_envelope", f"tags[{i}] must be [vehicle id >= 0, {TAG_BYTES} bytes]")
        if pair[0] in out:
            raise MessageRejected("bad_envelope", f"tags name vehicle {pair[0]} twice")
        out[pair[0]] = pair[1]
    return out


def decode(payload: bytes) -> Message:
    """Decode a message that needs no verifier: GCS-signed types must go through ``security.Verifier``.

    A vehicle's message is returned whether it carries the vehicle's signature
    or not, unchecked: the daemon checks it against the mission's keys
    (``inbound.py``), the GCS against the mission it trusts (``gcs/link.py``).
    """
    env = decode_envelope(payload)
    if env.message.TYPE in SIGNED_TYPES:
        raise MessageRejected("needs_verifier", f"{env.message.TYPE} messages are signed: check them with Verifier.verify")
    return env.message
