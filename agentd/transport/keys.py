"""The key space under ``uav/<fleet>/`` and a small key-expression matcher.

Keys (see docs/PROTOCOL.md):
- ``uav/<fleet>/v/<id>/alive``     liveliness token of vehicle ``id``
- ``uav/<fleet>/v/<id>/state``     VehicleState, a few Hz
- ``uav/<fleet>/v/<id>/proposal``  DSA Proposal, once per (epoch, round)
- ``uav/<fleet>/v/<id>/obs``       Observation, once per completed observation
- ``uav/<fleet>/v/<id>/status``    queryable answering StatusQuery with StatusReply
- ``uav/<fleet>/v/<id>/constraints`` queryable answering with the ConstraintSet vehicle ``id`` holds
- ``uav/<fleet>/gcs/mission``      signed MissionOffer (published by the GCS, served by vehicles)
- ``uav/<fleet>/gcs/cmd/<id|all>`` signed Command
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

VEHICLE_LEAVES = ("alive", "state", "proposal", "obs", "status", "constraints")
_FLEET = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_CHUNK = re.compile(r"^(\*\*|\*|[^*$?#/]+)$")

VehicleSel = int | Literal["*"]


def check_fleet(fleet: str) -> str:
    """A fleet name is 1..64 of ``[A-Za-z0-9_-]`` so it is one plain key chunk."""
    if not isinstance(fleet, str) or not _FLEET.match(fleet):
        raise ValueError(f"fleet name must be 1..64 characters of [A-Za-z0-9_-], got {fleet!r}")
    return fleet


def check_keyexpr(keyexpr: str) -> str:
    """Reject what Zenoh would reject (empty chunks, stray wildcards, ``?``/``#``); ValueError."""
    if not isinstance(keyexpr, str) or not keyexpr:
        raise ValueError(f"key expression must be a non-empty string, got {keyexpr!r}")
    for chunk in keyexpr.split("/"):
        if not _CHUNK.match(chunk):
            raise ValueError(f"invalid key expression {keyexpr!r} (chunk {chunk!r})")
    return keyexpr


def is_concrete(keyexpr: str) -> bool:
    return "*" not in keyexpr and "$" not in keyexpr


def _vid(vehicle: VehicleSel) -> str:
    if vehicle == "*":
        return "*"
    if type(vehicle) is not int or vehicle < 0:
        raise ValueError(f"vehicle id must be an integer >= 0 or '*', got {vehicle!r}")
    return str(vehicle)


@dataclass(frozen=True, kw_only=True)
class KeyInfo:
    """What a concrete key names: ``kind`` is a vehicle leaf, ``mission`` or ``cmd``."""

    fleet: str
    kind: str
    vehicle: int | None = None  # the publishing vehicle for v/<id>/…
    target: int | Literal["all"] | None = None  # the addressee of gcs/cmd/<id|all>


@dataclass(frozen=True)
class Keys:
    """Key builders for one fleet; ``vehicle="*"`` gives the subscription wildcard."""

    fleet: str

    def __post_init__(self) -> None:
        check_fleet(self.fleet)

    @property
    def prefix(self) -> str:
        return f"uav/{self.fleet}"

    def vehicle(self, vehicle: VehicleSel, leaf: str) -> str:
        if leaf not in VEHICLE_LEAVES:
            raise ValueError(f"leaf must be one of {VEHICLE_LEAVES}, got {leaf!r}")
        return f"{self.prefix}/v/{_vid(vehicle)}/{leaf}"

    def alive(self, vehicle: VehicleSel = "*") -> str:
        return self.vehicle(vehicle, "alive")

    def state(self, vehicle: VehicleSel = "*") -> str:
        return self.vehicle(vehicle, "state")

    def proposal(self, vehicle: VehicleSel = "*") -> str:
        return self.vehicle(vehicle, "proposal")

    def obs(self, vehicle: VehicleSel = "*") -> str:
        return self.vehicle(vehicle, "obs")

    def status(self, vehicle: VehicleSel = "*") -> str:
        return self.vehicle(vehicle, "status")

    def constraints(self, vehicle: VehicleSel = "*") -> str:
        return self.vehicle(vehicle, "constraints")

    def mission(self) -> str:
        return f"{self.prefix}/gcs/mission"

    def cmd(self, target: int | Literal["all", "*"] = "*") -> str:
        chunk = target if target == "all" or target == "*" else _vid(target)
        return f"{self.prefix}/gcs/cmd/{chunk}"

    def parse(self, key: str) -> KeyInfo | None:
        """What a concrete key of this fleet names, or None for anything else."""
        parts = key.split("/")
        if parts[:2] != ["uav", self.fleet]:
            return None
        rest = parts[2:]
        if len(rest) == 3 and rest[0] == "v" and rest[2] in VEHICLE_LEAVES and rest[1].isdigit():
            return KeyInfo(fleet=self.fleet, kind=rest[2], vehicle=int(rest[1]))
        if rest == ["gcs", "mission"]:
            return KeyInfo(fleet=self.fleet, kind="mission")
        if len(rest) == 3 and rest[:2] == ["gcs", "cmd"] and (rest[2] == "all" or rest[2].isdigit()):
            return KeyInfo(fleet=self.fleet, kind="cmd", target="all" if rest[2] == "all" else int(rest[2]))
        return None


def intersects(a: str, b: str) -> bool:
    """Whether two key expressions (with ``*`` = one chunk, ``**`` = any chunks) share a key."""
    return _intersects(tuple(a.split("/")), tuple(b.split("/")))


@lru_cache(maxsize=4096)
def _intersects(a: tuple[str, ...], b: tuple[str, ...]) -> bool:
    if not a and not b:
        return True
    if a and a[0] == "**":
        return _intersects(a[1:], b) or (bool(b) and _intersects(a, b[1:]))
    if b and b[0] == "**":
        return _intersects(a, b[1:]) or (bool(a) and _intersects(a[1:], b))
    if not a or not b:
        return False
    if a[0] == "*" or b[0] == "*" or a[0] == b[0]:
        return _intersects(a[1:], b[1:])
    return False
