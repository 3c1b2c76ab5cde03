"""Building the GCS's signed messages from operator input (pure: time comes in as an argument).

Every builder validates first and raises ``UsageError`` (a bad option value) or
``MissionError`` (a bad mission or zone, naming the source and field path), so a
bad input never reaches the network.

Revisions. The vehicles keep, per signing key and message type, the last revision
they accepted and refuse anything not above it. The GCS keeps no local state, so
a revision is the wall clock in milliseconds since the UNIX epoch: monotonic across
invocations (one operator can not type two commands in the same millisecond) as
long as the GCS clock does not step back. A mission upload takes
``max(mission.revision, now_ms)`` unless the operator names one with ``--revision``.

Binding. Every signed body names the fleet it is for, so a key trusted by two
fleets cannot have one fleet's command replayed into the other; a command may
also name the mission revision it applies to. By default a command is bound to
the mission revision the fleet flies now: the GCS asks the vehicles' status
first and takes the highest revision any of them flies (:func:`current_revision`),
so a command drawn against the current mission never steers a vehicle flying
another one. ``--mission-revision REV`` binds it to REV instead, and
``--mission-revision any`` sends it unbound (whatever each vehicle flies: for a
fleet that cannot answer status queries, e.g. an RTL during a link outage).
"""

from __future__ import annotations

import math
from dataclasses import replace
from collections.abc import Iterable, Mapping
from typing import Any, Literal

from agentd.errors import MissionError
from agentd.model.mission import Goal, Mission
from agentd.model.bounds import MAX_REVISION
from agentd.model.template import mission_to_dict, parse_no_fly_zone, parse_threat, parse_zone_id
from agentd.wire import Command, MissionOffer
from gcs.errors import UsageError

VehicleTarget = int | Literal["all"]
ANY_REVISION: Literal["any"] = "any"  # --mission-revision any: unbound
MissionBinding = int | Literal["any"] | None  # None: the fleet's current revision, looked up before signing
GOALS = tuple(g.value for g in Goal)
MAX_VEHICLE_ID = 255  # vehicle ids are MAVLink system ids


def now_revision(now_s: float) -> int:
    """The revision of a message issued at UNIX time ``now_s``: milliseconds since the epoch."""
    return int(now_s * 1000)


def mission_revision(mission: Mission, explicit: int | None, now_s: float) -> int:
    """The revision an upload carries: ``explicit`` if given, else max(mission's, now in ms)."""
    if explicit is not None:
        if explicit < 0:
            raise UsageError("--revision", f"expected an integer >= 0, got {explicit}")
        return explicit
    return max(mission.revision, now_revision(now_s))


def mission_offer(mission: Mission, revision: int, now_s: float, fleet: str) -> MissionOffer:
    """The MissionOffer of ``mission`` at ``revision`` for ``fleet`` (the template's own revision field agrees)."""
    return MissionOffer(revision=revision, mission=mission_to_dict(replace(mission, revision=revision)),
                        issued_at=now_s, fleet=fleet)


def parse_mission_revision(value: str | int | None, option: str = "--mission-revision") -> MissionBinding:
    """What a command is bound to: None (look up the fleet's current revision), ``"any"``, or a revision >= 0."""
    if value is None or value == ANY_REVISION:
        return value  # type: ignore[return-value]
    try:
        rev = int(value)
    except (TypeError, ValueError):
        raise UsageError(option, f"expected a mission revision 0..{MAX_REVISION} or 'any', got {value!r}") from None
    if not 0 <= rev <= MAX_REVISION:
        raise UsageError(option, f"expected a mission revision 0..{MAX_REVISION} or 'any', got {rev}")
    return rev


def current_revision(statuses: Iterable[Mapping[str, Any]]) -> int | None:
    """The highest mission revision the vehicles' status replies say they fly (None if none flies one).

    A vehicle without a mission reports ``mission: null`` (and revision 0): it flies none.
    """
    revs = [s.get("revision") for s in statuses if not ("mission" in s and s["mission"] is None)]
    return max((r for r in revs if type(r) is int and r >= 0), default=None)


def parse_vehicle(text: str, option: str = "--vehicle") -> VehicleTarget:
    """``all`` or a vehicle id 1..255."""
    if text == "all":
        return "all"
    try:
        vid = int(text)
    except ValueError:
        raise UsageError(option, f"expected a vehicle id (1..{MAX_VEHICLE_ID}) or 'all', got {text!r}") from None
    if not 1 <= vid <= MAX_VEHICLE_ID:
        raise UsageError(option, f"expected a vehicle id (1..{MAX_VEHICLE_ID}) or 'all', got {vid}")
    return vid


def parse_polygon(text: str, option: str = "--polygon") -> list[list[float]]:
    """``"x,y x,y x,y ..."`` (metres east,north) into ``[[x, y], ...]``; the shape is checked later."""
    points: list[list[float]] = []
    for i, pair in enumerate(text.split()):
        parts = pair.split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            x, y = float(parts[0]), float(parts[1])
        except ValueError:
            raise UsageError(option, f"point {i + 1} {pair!r}: expected 'east,north' in metres, e.g. '250,220'") from None
        if not (math.isfinite(x) and math.isfinite(y)):
            raise UsageError(option, f"point {i + 1} {pair!r}: coordinates must be finite")
        points.append([x, y])
    if len(points) < 3:
        raise UsageError(option, f"expected at least 3 points 'x,y x,y x,y', got {len(points)}")
    return points


def nfz_args(zone_id: str, polygon: str, *, option: str = "--polygon", source: str = "nfz add") -> dict[str, Any]:
    """The args of an ``nfz_add`` command, validated as the vehicles will (parse_no_fly_zone)."""
    args: dict[str, Any] = {"id": zone_id, "polygon": parse_polygon(polygon, option)}
    parse_no_fly_zone(args, source=source)
    return args


def zone_id_args(zone_id: str, *, source: str) -> dict[str, Any]:
    """The args of an ``nfz_remove`` / ``threat_remove`` command, validated as the vehicles will."""
    args: dict[str, Any] = {"id": zone_id}
    parse_zone_id(args, source=source)
    return args


def threat_args(zone_id: str, polygon: str, penalty: float, *, option: str = "--polygon",
                source: str = "threat add") -> dict[str, Any]:
    """The args of a ``threat_add`` command, validated as the vehicles will (parse_threat)."""
    args: dict[str, Any] = {"id": zone_id, "polygon": parse_polygon(polygon, option), "penalty": penalty}
    parse_threat(args, source=source)
    return args


def goal_args(kind: str, *, w_eci: float | None = None, w_time: float | None = None,
              w_threat: float | None = None) -> dict[str, Any]:
    """The args of a ``goal`` command; weights only for ``weighted`` (the template's rule)."""
    if kind not in GOALS:
        raise UsageError("goal", f"expected one of {', '.join(GOALS)}, got {kind!r}")
    given = {"w_eci": w_eci, "w_time": w_time, "w_threat": w_threat}
    if kind != Goal.WEIGHTED.value:
        extra = [name for name, v in given.items() if v is not None]
        if extra:
            raise UsageError(f"--{extra[0].replace('_', '-')}", f"weights apply only to the goal 'weighted', not {kind!r}")
        return {"kind": kind}
    weights = {"w_eci": 1.0 if w_eci is None else w_eci, "w_time": w_time or 0.0, "w_threat": w_threat or 0.0}
    for name, v in weights.items():
        if not (math.isfinite(v) and v >= 0):
            raise UsageError(f"--{name.replace('_', '-')}", f"expected a finite weight >= 0, got {v:g}")
    if not any(weights.values()):
        raise UsageError("--w-eci", "expected at least one weight > 0 for the goal 'weighted'")
    return {"kind": kind, **weights}


def command(kind: str, target: VehicleTarget, args: dict[str, Any], now_s: float, fleet: str,
            mission_revision: int | None = None) -> Command:
    """A Command of ``kind`` for ``target`` of ``fleet`` (of that mission revision, if given); revision = now in ms."""
    try:
        return Command(revision=now_revision(now_s), target_vehicle=target, kind=kind, args=args, issued_at=now_s,
                       fleet=fleet, mission_revision=mission_revision)
    except ValueError as e:  # our own builders feed it; a failure here names the bad piece
        raise MissionError(str(e), source=f"{kind} command") from None
