"""Operator actions from the ``gcs serve`` page: checked, previewed, then signed and sent like the CLI's.

Theory of operation. The page posts an action as JSON; :func:`parse_action`
turns it into the very ``(kind, target, args)`` the CLI builds, through the
same validators (``gcs.messages``: a polygon is checked as the vehicles will
check it), plus what only the map can know: the vehicle must be one of this
fleet, a removal must name a zone added in flight. Anything wrong raises
:class:`ActionRefused` with a sentence for the page, and nothing is signed.
:func:`affected` lists what each vehicle will do, for the confirmation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from agentd.errors import MissionError
from gcs import messages
from gcs.errors import ActionRefused, UsageError

ZONE_KINDS = ("nfz_add", "threat_add", "nfz_remove", "threat_remove")
SIMPLE_KINDS = ("rtl", "hold", "resume")
MAX_VERTICES = 64  # a hand-drawn zone; more is a mistake or an attack on the page
MAX_COORD_M = 1.0e6  # metres from the origin: a mission spans kilometres, not continents
DOES = {"nfz_add": "adds no-fly zone {id} and replans around it", "threat_add": "adds threat {id} and replans",
        "nfz_remove": "lifts no-fly zone {id}", "threat_remove": "lifts threat {id}",
        "rtl": "returns to launch", "hold": "holds position", "resume": "resumes the mission"}


@dataclass(frozen=True, kw_only=True)
class Action:
    """One checked operator action, ready to be signed."""

    kind: str
    target: messages.VehicleTarget
    args: dict[str, Any]


def _vehicle(value: Any, known: Sequence[int]) -> messages.VehicleTarget:
    text = "all" if value is None else str(value)
    try:
        target = messages.parse_vehicle(text, option="vehicle")
    except UsageError as e:
        raise ActionRefused(e.detail) from None
    if target != "all" and target not in known:
        raise ActionRefused(f"vehicle {target} is not in this fleet (known: {', '.join(map(str, known)) or 'none'})")
    return target


def _polygon_text(value: Any) -> str:
    """A polygon from the page (a list of [east, north]) as the CLI's ``"x,y x,y ..."``, bounded."""
    if not isinstance(value, list) or not 3 <= len(value) <= MAX_VERTICES:
        n = len(value) if isinstance(value, list) else "no"
        raise ActionRefused(f"polygon: expected 3 to {MAX_VERTICES} points, got {n}")
    points = []
    for i, p in enumerate(value):
        ok = isinstance(p, list) and len(p) == 2 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) and abs(c) <= MAX_COORD_M
            for c in p)
        if not ok:
            raise ActionRefused(f"polygon: point {i + 1} must be [east, north] in metres within "
                                f"{MAX_COORD_M:g} m of the origin, got {str(p)[:40]}")
        points.append(f"{p[0]:.2f},{p[1]:.2f}")
    return " ".join(points)


def parse_action(body: Any, *, known_vehicles: Sequence[int], flight_zones: Sequence[Mapping[str, Any]],
                 template_zones: Sequence[str]) -> Action:
    """The checked action the page asked for, or ActionRefused saying what was wrong."""
    if not isinstance(body, dict):
        raise ActionRefused("expected a JSON object {action, vehicle, ...}")
    kind = body.get("action")
    if kind not in ZONE_KINDS + SIMPLE_KINDS:
        raise ActionRefused(f"unknown action {str(kind)[:40]!r} (one of {', '.join(ZONE_KINDS + SIMPLE_KINDS)})")
    target = _vehicle(body.get("vehicle"), known_vehicles)
    if kind in SIMPLE_KINDS:
        return Action(kind=kind, target=target, args={})
    zid = body.get("id")
    if not isinstance(zid, str) or not zid.strip():
        raise ActionRefused("zone id: expected a name, e.g. crane-1")
    zid = zid.strip()
    try:
        if kind.endswith("_remove"):
            noun = kind.split("_")[0]
            if zid in template_zones:
                raise ActionRefused(f"{zid} is a zone of the mission template: it changes with a new upload only")
            if not any(z.get("id") == zid and z.get("kind") == noun for z in flight_zones):
                raise ActionRefused(f"no {noun} {zid!r} was added in flight")
            return Action(kind=kind, target=target, args=messages.zone_id_args(zid, source=f"{noun} remove"))
        if zid in template_zones:
            raise ActionRefused(f"zone id {zid!r} is taken by the mission template")
        polygon = _polygon_text(body.get("polygon"))
        if kind == "nfz_add":
            args = messages.nfz_args(zid, polygon, option="polygon", source="nfz add")
        else:
            penalty = body.get("penalty", 1.0)
            if isinstance(penalty, bool) or not isinstance(penalty, (int, float)):
                raise ActionRefused(f"penalty: expected a cost per metre (a number), got {str(penalty)[:20]!r}")
            args = messages.threat_args(zid, polygon, float(penalty), option="polygon", source="threat add")
    except (UsageError, MissionError) as e:
        raise ActionRefused(str(e)) from None
    return Action(kind=kind, target=target, args=args)


def affected(action: Action, vehicles: Sequence[Mapping[str, Any]], known: Sequence[int] = ()) -> list[dict[str, Any]]:
    """Per vehicle the action reaches (heard from, or in the mission): what it will do and what it does now."""
    does = DOES[action.kind].format(id=action.args.get("id", ""))
    heard = {v.get("id"): v for v in vehicles}
    ids = sorted(set(heard) | set(known)) if action.target == "all" else [action.target]
    rows = []
    for vid in ids:
        v = heard.get(vid)
        now = f"{v.get('mode') or '-'}, committed to {v.get('committed') or 'nothing'}" if v else "never heard from"
        rows.append({"vehicle": vid, "lost": v is None or bool(v.get("lost")), "does": does, "now": now})
    return rows
