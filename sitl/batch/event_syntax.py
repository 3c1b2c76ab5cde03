"""Reading scheduled events: the short text syntax and YAML/JSON event files (grammar in docs/MODEL.md).

``KIND@WHEN[:ARG[:ARG]]``; ``WHEN`` is a fraction of the horizon (``0.3`` or
``30%``) or, written as a whole number, a step (``300``). Every error is a
``ScenarioError`` naming the event and what was wrong.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Callable

import yaml

from sitl.batch.errors import ScenarioError
from sitl.batch.events import (
    MAX_EVENTS,
    PRESETS,
    Event,
    PrioritiesSwapped,
    RatesChanged,
    TargetsAdded,
    TargetsRemoved,
    VehicleJoined,
    VehicleLost,
    When,
    ZoneAppeared,
)

_SPEC = re.compile(r"^\s*([a-z]+)@([^:]+)(?::(.*))?$")
_MAX_FILE_BYTES = 1_000_000


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{what}: expected a finite number, got {text!r}")
    return value


def _integer(text: str, what: str) -> int:
    if not re.fullmatch(r"\s*\d+\s*", text):
        raise ScenarioError(f"{what}: expected a whole number, got {text!r}")
    return int(text)


def parse_when(text: str, what: str = "time") -> When:
    """``0.3`` / ``30%``: a fraction of the horizon; ``300``: a step."""
    t = text.strip()
    if t.endswith("%"):
        return When(fraction=_number(t[:-1], what) / 100.0)
    if re.fullmatch(r"\d+", t):
        return When(step=int(t))
    return When(fraction=_number(t, what))


def _point(text: str, what: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise ScenarioError(f"{what}: expected a point x,y in metres, got {text!r}")
    return (_number(parts[0], what), _number(parts[1], what))


def _amount(text: str, what: str) -> dict[str, Any]:
    t = text.strip()
    if t.endswith("%"):
        return {"share": _number(t[:-1], what) / 100.0}
    return {"count": _integer(t, what)}


def _args(kind: str, args: list[str], low: int, high: int, usage: str) -> None:
    if not low <= len(args) <= high:
        raise ScenarioError(f"{kind} takes {usage}, got {len(args)} argument(s)")


def _lost(when: When, args: list[str]) -> Event:
    _args("lost", args, 0, 1, "at most a vehicle id (lost@0.3:2)")
    return VehicleLost(when=when, vehicle=_integer(args[0], "lost vehicle") if args else None)


def _join(when: When, args: list[str]) -> Event:
    _args("join", args, 0, 2, "at most a vehicle id and a home (join@0.3:5:20,20)")
    vid = _integer(args[0], "join vehicle") if args else None
    return VehicleJoined(when=when, vehicle=vid, home=_point(args[1], "join home") if len(args) > 1 else None)


def _add(when: When, args: list[str]) -> Event:
    _args("add", args, 1, 1, "a number of targets or a share (add@0.4:25%)")
    return TargetsAdded(when=when, **_amount(args[0], "add"))


def _remove(when: When, args: list[str]) -> Event:
    _args("remove", args, 1, 1, "a number, a share or target ids (remove@0.4:t3,t7)")
    a = args[0].strip()
    if re.fullmatch(r"\d+|[\d.]+%", a):
        return TargetsRemoved(when=when, **_amount(a, "remove"))
    return TargetsRemoved(when=when, ids=tuple(i.strip() for i in a.split(",")))


def _polygon(text: str, kind: str) -> tuple[tuple[float, float], ...] | None:
    t = text.strip()
    if t == "band":
        return None
    return tuple(_point(p, f"{kind} polygon") for p in t.split())


def _zone(kind: str) -> Callable[[When, list[str]], Event]:
    def read(when: When, args: list[str]) -> Event:
        if kind == "nfz":
            _args(kind, args, 0, 1, "at most a polygon (nfz@0.3:'0,18 40,18 40,22 0,22'), default the band")
            return ZoneAppeared(when=when, kind="nfz", polygon=_polygon(args[0], kind) if args else None)
        _args(kind, args, 0, 2, "at most a polygon (or 'band') and a penalty per metre")
        penalty = _number(args[1], "threat penalty") if len(args) > 1 else 1.0
        return ZoneAppeared(when=when, kind="threat", polygon=_polygon(args[0], kind) if args else None,
                            penalty=penalty)
    return read


def _pe(when: When, args: list[str]) -> Event:
    _args("pe", args, 1, 1, "target=value pairs (pe@0.5:t3=1e-3,t4=1e-4)")
    pairs = []
    for item in args[0].split(","):
        tid, eq, value = item.partition("=")
        if not eq or not tid.strip():
            raise ScenarioError(f"pe: expected target=value, got {item!r}")
        pairs.append((tid.strip(), _number(value, f"pe {tid.strip()}")))
    return RatesChanged(when=when, rates=tuple(pairs))


def _swap(when: When, args: list[str]) -> Event:
    _args("swap", args, 0, 1, "at most a number of targets to raise")
    return PrioritiesSwapped(when=when, count=_integer(args[0], "swap count") if args else None)


_READERS: dict[str, Callable[[When, list[str]], Event]] = {
    "lost": _lost, "join": _join, "add": _add, "remove": _remove, "nfz": _zone("nfz"), "threat": _zone("threat"),
    "pe": _pe, "swap": _swap,
}


def parse_event(text: str) -> Event:
    """One event in the short syntax, e.g. ``lost@0.3``, ``add@0.4:25%``, ``pe@300:t3=1e-3``."""
    if not isinstance(text, str) or len(text) > 20_000:
        raise ScenarioError(f"bad event {str(text)[:60]!r}: expected a short string KIND@WHEN[:ARGS]")
    m = _SPEC.match(text)
    if m is None:
        raise ScenarioError(f"bad event {text!r}: expected KIND@WHEN[:ARGS], e.g. lost@0.3 or add@0.4:25%")
    kind, when, rest = m.group(1), m.group(2), m.group(3)
    reader = _READERS.get(kind)
    if reader is None:
        raise ScenarioError(f"bad event {text!r}: unknown kind {kind!r}; known: {', '.join(_READERS)}")
    try:
        return reader(parse_when(when, "time"), rest.split(":") if rest is not None else [])
    except ScenarioError as e:
        raise ScenarioError(f"bad event {text!r}: {e}") from None


def parse_events(texts: list[str]) -> tuple[Event, ...]:
    """Several events in the short syntax, in the order given."""
    if len(texts) > MAX_EVENTS:
        raise ScenarioError(f"at most {MAX_EVENTS} events per scenario, got {len(texts)}")
    return tuple(parse_event(t) for t in texts)


_FIELDS = {"lost": {"vehicle"}, "join": {"vehicle", "home"}, "add": {"count", "share"},
           "remove": {"count", "share", "ids"}, "nfz": {"polygon"}, "threat": {"polygon", "penalty"},
           "pe": {"rates"}, "swap": {"count"}}


def _file_when(value: object, where: str) -> When:
    if isinstance(value, bool):
        raise ScenarioError(f"{where}: at: expected a fraction (0.3, '30%') or a step (300), got {value!r}")
    if isinstance(value, int):
        return When(step=value)
    if isinstance(value, float):
        return When(fraction=value)
    if isinstance(value, str):
        return parse_when(value, f"{where}: at")
    raise ScenarioError(f"{where}: at: expected a fraction (0.3, '30%') or a step (300), got {value!r}")


def event_from_mapping(d: object, where: str) -> Event:
    """One event of an event file: ``{kind: lost, at: 0.3, vehicle: 2}`` (or a short-syntax string)."""
    if isinstance(d, str):
        return parse_event(d)
    if not isinstance(d, dict) or "kind" not in d or "at" not in d:
        raise ScenarioError(f"{where}: expected a mapping with 'kind' and 'at' (or a string like lost@0.3)")
    kind = d["kind"]
    if kind not in _FIELDS:
        raise ScenarioError(f"{where}: unknown kind {kind!r}; known: {', '.join(_FIELDS)}")
    extra = set(d) - {"kind", "at"} - _FIELDS[kind]
    if extra:
        raise ScenarioError(f"{where}: {kind} does not take {', '.join(sorted(map(str, extra)))}; "
                            f"it takes {', '.join(sorted(_FIELDS[kind])) or 'nothing'}")
    when = _file_when(d["at"], where)
    args = {k: v for k, v in d.items() if k not in ("kind", "at")}
    try:
        if kind in ("nfz", "threat"):
            poly = args.get("polygon")
            polygon = None if poly is None else tuple(tuple(float(c) for c in p) for p in poly)
            return ZoneAppeared(when=when, kind=kind, polygon=polygon,  # type: ignore[arg-type]
                                penalty=float(args.get("penalty", 1.0)))
        if kind == "pe":
            rates = args.get("rates")
            if not isinstance(rates, dict):
                raise ScenarioError("rates: expected a mapping target: P_E per second")
            return RatesChanged(when=when, rates=tuple((str(k), v) for k, v in rates.items()))
        if kind == "join" and args.get("home") is not None:
            args["home"] = tuple(float(c) for c in args["home"])
        if kind == "remove" and "ids" in args:
            args["ids"] = tuple(str(i) for i in args["ids"])
        cls = {"lost": VehicleLost, "join": VehicleJoined, "add": TargetsAdded, "remove": TargetsRemoved,
               "swap": PrioritiesSwapped}[kind]
        return cls(when=when, **args)
    except ScenarioError as e:
        raise ScenarioError(f"{where}: {e}") from None
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{where}: {kind}: {e}") from None


def load_events(path: str | Path) -> tuple[Event, ...]:
    """The events of a YAML or JSON file: a list of mappings or short-syntax strings."""
    p = Path(path)
    try:
        if p.stat().st_size > _MAX_FILE_BYTES:
            raise ScenarioError(f"{p}: an event file is at most {_MAX_FILE_BYTES} bytes")
        data = yaml.safe_load(p.read_text())
    except OSError as e:
        raise ScenarioError(f"{p}: cannot read the event file: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise ScenarioError(f"{p}: invalid YAML/JSON: {str(e).splitlines()[0]}") from None
    if not isinstance(data, list):
        raise ScenarioError(f"{p}: expected a list of events, got {type(data).__name__}")
    if len(data) > MAX_EVENTS:
        raise ScenarioError(f"{p}: at most {MAX_EVENTS} events, got {len(data)}")
    return tuple(event_from_mapping(item, f"{p}: event {i}") for i, item in enumerate(data))


def split_scenario(name: str) -> tuple[str, tuple[Event, ...]]:
    """``priority+lost+zone`` -> the base name and the presets' events, in order."""
    base, *presets = name.split("+")
    unknown = [p for p in presets if p not in PRESETS]
    if unknown or not base:
        raise ScenarioError(f"scenario {name!r}: unknown preset {', '.join(unknown) or '(empty base)'}; "
                            f"presets: {', '.join(f'{k} ({v})' for k, v in PRESETS.items())}")
    return base, tuple(parse_event(PRESETS[p]) for p in presets)
