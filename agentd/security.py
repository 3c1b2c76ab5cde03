"""Signing and checking GCS messages: Ed25519 keys, signatures and the replay guard.

Theory of operation. The GCS holds a private key; every vehicle holds the
public keys it trusts. A signed envelope carries ``sig`` = Ed25519 over
:func:`agentd.wire.canonical` ``(type, body)`` and ``key`` = the signer's key id
(first 8 bytes of SHA-256 of the raw public key, hex). :class:`Verifier` checks,
in this order: the envelope decodes (``malformed``), it is signed
(``unsigned``), the key is trusted (``unknown_key``), the signature holds
(``bad_signature``), the signed body names this verifier's fleet (``wrong_fleet``:
one operator key may be trusted by several fleets, and a message signed for one
must not steer another), and the revision is new for that (key, type): a revision
equal to the last accepted one with the same body is a ``duplicate`` (a GCS
re-announcing, a peer re-serving the mission), anything else not above it is a
``replay``. Each rejection raises :class:`agentd.wire.MessageRejected` with that
reason, bumps ``verifier.counters[reason]`` and logs one line (at most one per
reason every 5 s, saying how many were suppressed). The guard (last
revision and body digest per key and type) is exported and imported as plain
data so the state store keeps it across restarts. :meth:`Verifier.authentic`
runs only the signature checks, for signed commands a peer relays long after
the GCS sent them (the no-fly zones a vehicle missed); the daemon then applies
its own rule for whether such a command still applies.
"""

from __future__ import annotations

import hashlib
import hmac
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey

from agentd.errors import MissionError
from agentd.ratelimit import RateLimiter
from agentd.wire import (KX_BYTES, PEER_SIGNED_TYPES, SIGNED_TYPES, TAG_BYTES, Command, Envelope, Message,
                         MessageRejected, MissionOffer, Observation, Proposal, SignedMessage, StatusReply, VehicleState,
                         canonical, decode_envelope, envelope_bytes, from_body, tag_bytes, to_body)

if TYPE_CHECKING:
    from agentd.model.mission import Mission

log = logging.getLogger(__name__)

REJECTIONS = ("malformed", "unsigned", "unknown_key", "bad_signature", "wrong_fleet", "replay", "duplicate")


def key_id(public_key: Ed25519PublicKey) -> str:
    """The short id of a public key: hex of the first 8 bytes of SHA-256 of its raw form."""
    return raw_key_id(public_raw(public_key))


def raw_key_id(raw: bytes) -> str:
    """:func:`key_id` of a raw 32-byte public key (as a mission lists it)."""
    return hashlib.sha256(raw).digest()[:8].hex()


def public_raw(public_key: Ed25519PublicKey) -> bytes:
    """The 32 raw bytes of a public key: what a mission's ``vehicles[i].key`` carries."""
    return public_key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


@dataclass(frozen=True)
class SigningKey:
    """A private Ed25519 key with its key id."""

    private: Ed25519PrivateKey
    id: str

    @classmethod
    def from_private(cls, private: Ed25519PrivateKey) -> SigningKey:
        return cls(private=private, id=key_id(private.public_key()))

    @property
    def public(self) -> Ed25519PublicKey:
        return self.private.public_key()


def generate_keypair(directory: str | os.PathLike[str], name: str = "gcs", *, overwrite: bool = False) -> tuple[Path, Path]:
    """Write ``<name>.key`` (PKCS#8 PEM, mode 0600) and ``<name>.pub`` into ``directory``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    priv_path, pub_path = d / f"{name}.key", d / f"{name}.pub"
    private = Ed25519PrivateKey.generate()
    pem = private.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
    # Created with 0600 from the start: no window in which the key is world-readable.
    fd = os.open(priv_path, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, pem)
        os.fsync(fd)
    finally:
        os.close(fd)
    pub_pem = private.public_key().public_bytes(serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo)
    pub_path.write_bytes(pub_pem)
    return priv_path, pub_path


def load_signing_key(path: str | os.PathLike[str]) -> SigningKey:
    """Load a PEM Ed25519 private key; MissionError names the file when it is not one."""
    p = Path(path)
    try:
        data = p.read_bytes()
        private = serialization.load_pem_private_key(data, password=None)
    except (OSError, ValueError, TypeError) as e:
        raise MissionError(f"cannot load an Ed25519 private key: {e}", source=str(p)) from None
    if not isinstance(private, Ed25519PrivateKey):
        raise MissionError("not an Ed25519 private key", source=str(p))
    if p.stat().st_mode & 0o077:
        log.warning("security.key_permissions path=%s mode=%o (should be 0600)", p, p.stat().st_mode & 0o777)
    return SigningKey.from_private(private)


def load_verify_keys(source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> dict[str, Ed25519PublicKey]:
    """Trusted public keys by key id, from a directory of ``*.pub`` files or a list of files."""
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        paths = sorted(p.glob("*.pub")) if p.is_dir() else [p]
    else:
        paths = [Path(x) for x in source]
    keys: dict[str, Ed25519PublicKey] = {}
    for path in paths:
        try:
            public = serialization.load_pem_public_key(path.read_bytes())
        except (OSError, ValueError, TypeError) as e:
            raise MissionError(f"cannot load an Ed25519 public key: {e}", source=str(path)) from None
        if not isinstance(public, Ed25519PublicKey):
            raise MissionError("not an Ed25519 public key", source=str(path))
        keys[key_id(public)] = public
    if not keys:
        raise MissionError("no trusted public keys found (expected *.pub files)", source=str(source))
    return keys


def sign(type_: str, body: Mapping[str, Any], key: SigningKey, *, sender: str = "gcs") -> bytes:
    """A signed envelope for ``type_`` (``mission`` or ``command``); the body is validated first."""
    if type_ not in SIGNED_TYPES:
        raise ValueError(f"only {sorted(SIGNED_TYPES)} messages are signed, not {type_!r}")
    message = from_body(type_, dict(body))  # raises MessageRejected on a bad body: never sign garbage
    assert isinstance(message, (MissionOffer, Command))
    return sign_message(message, key, sender=sender)


def sign_message(message: SignedMessage, key: SigningKey, *, sender: str = "gcs") -> bytes:
    """A signed envelope for an already built MissionOffer or Command."""
    if not isinstance(message, (MissionOffer, Command)):
        raise ValueError(f"{message.TYPE} messages are not signed")
    body = to_body(message)
    sig = key.private.sign(canonical(message.TYPE, body))
    return envelope_bytes(message.TYPE, body, sender, sig=sig, key=key.id)


@dataclass(frozen=True, kw_only=True)
class Verified:
    """A message whose signature holds and whose revision is new, not yet recorded."""

    message: SignedMessage
    key: str
    digest: str


class Verifier:
    """Checks signed GCS envelopes against trusted keys and a per-(key, type) replay guard."""

    def __init__(self, trusted_keys: Mapping[str, Ed25519PublicKey] | Iterable[Ed25519PublicKey], *,
                 fleet: str) -> None:
        self.fleet = fleet
        if isinstance(trusted_keys, Mapping):
            self._keys = dict(trusted_keys)
        else:
            self._keys = {key_id(k): k for k in trusted_keys}
        self._last: dict[tuple[str, str], tuple[int, str]] = {}
        self.counters: dict[str, int] = {"accepted": 0, **{r: 0 for r in REJECTIONS}}
        self._log_limit = RateLimiter()  # a flood of forgeries on a plain link must not fill the log

    def _reject(self, reason: str, detail: str) -> MessageRejected:
        self.counters[reason] += 1
        suppressed = self._log_limit.allow(reason)
        if suppressed is not None:
            level = logging.INFO if reason == "duplicate" else logging.WARNING
            log.log(level, "security.rejected reason=%s suppressed=%d %s", reason, suppressed, detail,
                    extra={"event": "security.rejected", "reason": reason})
        return MessageRejected(reason, detail)

    def check(self, payload: bytes) -> Verified:
        """Check a signed envelope without recording it; MessageRejected on any failure."""
        verified = self.authentic(payload)
        msg, key, digest = verified.message, verified.key, verified.digest
        last = self._last.get((key, msg.TYPE))
        if last is not None and msg.revision <= last[0]:
            if msg.revision == last[0] and digest == last[1]:
                raise self._reject("duplicate", f"{msg.TYPE} revision {msg.revision} key {key} already accepted")
            raise self._reject("replay", f"{msg.TYPE} revision {msg.revision} key {key} is not above {last[0]}")
        return verified

    def authentic(self, payload: bytes) -> Verified:
        """Check only that a trusted key signed this envelope (no replay guard; nothing recorded).

        For signed messages relayed by peers, which are older than the guard by
        nature; the caller decides what makes one still applicable.
        """
        try:
            env = decode_envelope(payload)
        except MessageRejected as e:
            raise self._reject("malformed", str(e)) from None
        msg = env.message
        if not isinstance(msg, (MissionOffer, Command)):
            raise self._reject("unsigned", f"{msg.TYPE} is not a signed message type")
        if env.sig is None or env.key is None or env.signed_bytes is None:
            raise self._reject("unsigned", f"{msg.TYPE} revision {msg.revision} carries no signature")
        public = self._keys.get(env.key)
        if public is None:
            raise self._reject("unknown_key", f"{msg.TYPE} revision {msg.revision} signed by untrusted key {env.key}")
        try:
            public.verify(env.sig, env.signed_bytes)
        except InvalidSignature:
            raise self._reject("bad_signature", f"{msg.TYPE} revision {msg.revision} key {env.key}: signature does not match") from None
        if msg.fleet != self.fleet:
            raise self._reject("wrong_fleet", f"{msg.TYPE} revision {msg.revision} key {env.key} is signed for fleet "
                                              f"{msg.fleet!r}, this is {self.fleet!r}")
        digest = hashlib.sha256(env.signed_bytes).hexdigest()
        return Verified(message=msg, key=env.key, digest=digest)

    def accept(self, verified: Verified) -> SignedMessage:
        """Record a checked message in the replay guard (call once it is also acted upon)."""
        slot = (verified.key, verified.message.TYPE)
        last = self._last.get(slot)
        if last is not None and verified.message.revision <= last[0]:
            raise self._reject("replay", f"{slot[1]} revision {verified.message.revision} key {slot[0]} is not above {last[0]}")
        self._last[slot] = (verified.message.revision, verified.digest)
        self.counters["accepted"] += 1
        return verified.message

    def verify(self, payload: bytes) -> SignedMessage:
        """Check and record in one step: the verified message, or MessageRejected."""
        return self.accept(self.check(payload))

    def last_revision(self, key: str, type_: str) -> int | None:
        """The last accepted revision for (key id, type), if any."""
        last = self._last.get((key, type_))
        return None if last is None else last[0]

    def export_guard(self) -> dict[str, dict[str, dict[str, Any]]]:
        """The replay guard as plain data: ``{key_id: {type: {"revision": n, "digest": hex}}}``."""
        out: dict[str, dict[str, dict[str, Any]]] = {}
        for (key, type_), (revision, digest) in sorted(self._last.items()):
            out.setdefault(key, {})[type_] = {"revision": revision, "digest": digest}
        return out

    def import_guard(self, guard: Mapping[str, Any]) -> None:
        """Restore an exported guard (kept revisions only ever move up); ValueError on bad data."""
        for key, per_type in guard.items():
            if not isinstance(key, str) or not isinstance(per_type, Mapping):
                raise ValueError(f"replay guard entry {key!r} is not a map of types")
            for type_, entry in per_type.items():
                if type_ not in SIGNED_TYPES or not isinstance(entry, Mapping):
                    raise ValueError(f"replay guard {key}/{type_} is not a signed type entry")
                revision, digest = entry.get("revision"), entry.get("digest")
                if type(revision) is not int or revision < 0 or not isinstance(digest, str):
                    raise ValueError(f"replay guard {key}/{type_} needs an integer revision and a digest")
                last = self._last.get((key, type_))
                if last is None or revision > last[0]:
                    self._last[(key, type_)] = (revision, digest)


# --- vehicle identity: peer messages signed by the vehicle they name ---------------------------------------

PEER_REJECTIONS = ("unsigned", "wrong_key", "bad_signature", "replayed")
MAX_AGE_WALL_S = 60.0  # a signed peer message older than this (wall seconds) is a replay, not a slow link


def sign_peer(message: Message, key: SigningKey, links: LinkKeys | None = None) -> bytes:
    """A vehicle's own message (proposal, state, observation, status reply, constraint set), signed with its key;
    with ``links``, also tagged for every peer it holds a link key with (``LinkKeys``)."""
    if message.TYPE not in PEER_SIGNED_TYPES:
        raise ValueError(f"{message.TYPE} is not a vehicle's message")
    body = to_body(message)
    sig = key.private.sign(canonical(message.TYPE, body))
    tags = links.tags(tag_bytes(message.TYPE, body)) if links is not None else None
    return envelope_bytes(message.TYPE, body, getattr(message, "vehicle"), sig=sig, key=key.id, tags=tags)


# --- link keys: one Ed25519 check per peer and process, then keyed BLAKE2b per message --------------------------

_LINK_PERSON = b"agentd-link-v1"  # BLAKE2b personalisation (<= 16 bytes): a pair key
_TAG_PERSON = b"agentd-tag-v1"  # ... and a message tag, so neither can stand for the other


class LinkKeys:
    """Pairwise link keys between vehicles, and the per-recipient tags a peer checks instead of the signature.

    Why: an Ed25519 check costs 120-220 us on these machines and a daemon checked one for every peer message:
    at 16 vehicles, 40% of its event loop's time went to ``verify``. Checking a keyed BLAKE2b tag costs about
    10 us (packing the body and one hash; bench/bench_identity.py).

    How: each daemon draws an X25519 key pair when it starts (never stored: a restart draws a new one) and
    announces the public half in its states (``VehicleState.kx``), which its Ed25519 key signs. For a pair of
    vehicles both derive ``K = BLAKE2b(X25519(own private, peer public) | fleet | lo id | hi id | lo public |
    hi public)`` (lo/hi: the two vehicles in ascending id order). A message from i carries, for each peer j it
    holds a key with, ``BLAKE2b-128(key=K, i | j | wire.tag_bytes(type, body))``: only i and j can make it, it
    names its direction (j cannot pass i's tag off as its own) and it covers the body the signature covers
    (packed as it goes on the wire rather than as ``canonical`` sorts it, so neither side sorts).

    Every message stays signed too, so the GCS and a peer without the pair key yet (just started, or i
    restarted and drew a new key) check the signature as before; a receiver whose tag checks out skips it.
    A tag is never weaker than the signature beside it: forging either needs a private key. The replay
    guard works on the body as before.
    """

    def __init__(self, vehicle: int, fleet: str, private: X25519PrivateKey | None = None) -> None:
        self.vehicle, self.fleet = vehicle, fleet
        self._private = private if private is not None else X25519PrivateKey.generate()
        self.public: bytes = self._private.public_key().public_bytes(serialization.Encoding.Raw,
                                                                      serialization.PublicFormat.Raw)
        self._peer_public: dict[int, bytes] = {}
        self._keys: dict[int, bytes] = {}

    def learn(self, peer: int, public: bytes) -> bool:
        """Take ``peer``'s link key from its *verified* state; True if it is new (the pair key is derived anew).

        ValueError for a key that yields no shared secret (a low-order point: all-zero X25519 output).
        """
        if len(public) != KX_BYTES:
            raise ValueError(f"a link key is {KX_BYTES} bytes, got {len(public)}")
        if peer == self.vehicle or self._peer_public.get(peer) == public:
            return False
        shared = self._private.exchange(X25519PublicKey.from_public_bytes(public))  # ValueError if all-zero
        lo, hi = sorted(((self.vehicle, self.public), (peer, public)))
        material = b"".join((shared, self.fleet.encode(), lo[0].to_bytes(8, "big"), hi[0].to_bytes(8, "big"),
                             lo[1], hi[1]))
        self._keys[peer] = hashlib.blake2b(material, digest_size=32, person=_LINK_PERSON).digest()
        self._peer_public[peer] = public
        return True

    def peers(self) -> list[int]:
        """The peers we hold a pair key with, ascending."""
        return sorted(self._keys)

    def _tag(self, key: bytes, sender: int, receiver: int, data: bytes) -> bytes:
        head = sender.to_bytes(8, "big") + receiver.to_bytes(8, "big")
        return hashlib.blake2b(head + data, key=key, digest_size=TAG_BYTES, person=_TAG_PERSON).digest()

    def tags(self, data: bytes) -> dict[int, bytes]:
        """Our tag on ``data`` (a message's ``wire.tag_bytes``) for every peer we hold a pair key with."""
        return {peer: self._tag(key, self.vehicle, peer, data) for peer, key in sorted(self._keys.items())}

    def check(self, sender: int, data: bytes, tags: Mapping[int, bytes] | None) -> bool | None:
        """Does ``sender``'s tag for us cover ``data``? None when there is none we can check (no tag for us, or
        no pair key with the sender yet); False when it does not (altered, or made with a key one side dropped)."""
        key = self._keys.get(sender)
        tag = tags.get(self.vehicle) if tags else None
        if key is None or tag is None:
            return None
        return hmac.compare_digest(tag, self._tag(key, sender, self.vehicle, data))


class PeerKeys:
    """The vehicle keys one mission lists: whether a peer message was signed by the vehicle it names.

    The mission is trusted (signed by the operator, or a local file), so its keys
    are exactly as trusted. The key id in the envelope only picks the reason:
    another vehicle's key id is ``wrong_key`` (a vehicle speaking for another),
    anything else that does not verify is ``bad_signature``.
    """

    def __init__(self, keys: Mapping[int, bytes]) -> None:
        self.raw = dict(keys)
        self._public = {v: Ed25519PublicKey.from_public_bytes(k) for v, k in keys.items()}
        self._ids = {v: raw_key_id(k) for v, k in keys.items()}
        self._owner = {kid: v for v, kid in self._ids.items()}

    def __contains__(self, vehicle: object) -> bool:
        return vehicle in self._public

    def key_id(self, vehicle: int) -> str | None:
        return self._ids.get(vehicle)

    def verify(self, env: Envelope) -> None:
        """MessageRejected (``unknown_vehicle``, ``unsigned``, ``wrong_key``, ``bad_signature``) unless the
        vehicle ``env`` names is listed and signed it."""
        vehicle = getattr(env.message, "vehicle", None)
        what = f"{env.message.TYPE} of vehicle {vehicle}"
        if vehicle not in self._public:
            raise MessageRejected("unknown_vehicle", f"{what}: the mission lists no such vehicle")
        if env.sig is None or env.key is None or env.signed_bytes is None:
            raise MessageRejected("unsigned", f"{what} carries no signature (the mission lists vehicle keys)")
        if env.key != self._ids.get(vehicle):  # type: ignore[arg-type]
            owner = self._owner.get(env.key)
            by = f"vehicle {owner}'s key" if owner is not None else f"key {env.key}, which the mission does not list"
            raise MessageRejected("wrong_key", f"{what} is signed with {by}")
        try:
            self._public[vehicle].verify(env.sig, env.signed_bytes)  # type: ignore[index]
        except InvalidSignature:
            raise MessageRejected("bad_signature", f"{what}: signature does not match its key") from None


def mission_keys(mission: Mission | None) -> PeerKeys | None:
    """The vehicle keys ``mission`` lists (None without a mission, or when it lists none: identity off)."""
    raw = mission.vehicle_keys() if mission is not None else None
    return PeerKeys(raw) if raw else None


def identity_problem(keys: Mapping[int, bytes], vehicle: int, key: SigningKey | None) -> str | None:
    """Why a daemon holding ``key`` cannot fly a mission listing ``keys`` as ``vehicle``, or None.

    Without its own listed key it could neither sign what it publishes nor be
    believed by its peers: it must refuse the mission, not fly deaf.
    """
    if not keys:
        return None
    listed = keys.get(vehicle)
    if key is None:
        return (f"the mission lists vehicle keys but this daemon has no key of its own: give it the private key "
                f"whose public half the mission lists for vehicle {vehicle} (agentd --vehicle-key PATH)")
    if listed is None:
        return f"the mission lists vehicle keys but none for vehicle {vehicle}"
    if public_raw(key.public) != listed:
        return (f"the mission lists key {raw_key_id(listed)} for vehicle {vehicle}, but this daemon's --vehicle-key "
                f"is {key.id}: another vehicle's key, or an old one")
    return None


def replay_stamp(message: Message) -> tuple[float, ...] | None:
    """What orders one sender's messages of a type (later is larger); None where another rule decides.

    Proposals: ``(sent_at, epoch, round)`` (several rounds may share a clock
    reading); states and status replies: ``t``. Observations are deduplicated by
    ``(vehicle, seq)`` by their handler.
    """
    if isinstance(message, Proposal):
        return (message.sent_at, float(message.epoch), float(message.round))
    if isinstance(message, (VehicleState, StatusReply)):
        return (message.t,)
    return None


def message_time(message: Message) -> float | None:
    """The mission time a vehicle's message was made at, if it carries one."""
    if isinstance(message, Proposal):
        return message.sent_at
    if isinstance(message, (VehicleState, Observation, StatusReply)):
        return message.t
    return None


class ReplayGuard:
    """Per (sender, type): refuse a signed message not newer than the newest accepted one, or too old to be live.

    In memory only: after a restart the age bound (:data:`MAX_AGE_WALL_S`) is
    what keeps an attacker's recording out.
    """

    def __init__(self) -> None:
        self._last: dict[tuple[int, str], tuple[float, ...]] = {}

    def check(self, message: Message, now: float, speedup: float) -> None:
        """MessageRejected(``replayed``) for an old or repeated message; else record it as the newest."""
        vehicle = getattr(message, "vehicle")
        t = message_time(message)
        if t is not None and now - t > MAX_AGE_WALL_S * speedup:
            raise MessageRejected("replayed", f"{message.TYPE} of vehicle {vehicle} is {now - t:.1f} mission s old, "
                                              f"over the {MAX_AGE_WALL_S:g} wall s a live message can be")
        stamp = replay_stamp(message)
        if stamp is None:
            return
        slot = (vehicle, message.TYPE)
        last = self._last.get(slot)
        if last is not None and stamp <= last:
            raise MessageRejected("replayed", f"{message.TYPE} of vehicle {vehicle} stamped {stamp} is not newer than "
                                              f"the last accepted {last}")
        self._last[slot] = stamp
