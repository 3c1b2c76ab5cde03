"""Scheduled events of a batch experiment: what changes in the mission, and when.

Theory of operation. An event is a frozen, self-validating dataclass saying
*when* (a fraction of the horizon, or a step) and *what*: a vehicle lost or
joining, targets added or removed, a no-fly zone or threat appearing, P_E
changing per target, priorities swapped. Events are written in a short text
syntax, ``KIND@WHEN[:ARG[:ARG]]`` (``lost@0.3``, ``add@0.4:25%``,
``nfz@0.3``; docs/MODEL.md has the grammar), or as a YAML/JSON list of
mappings or of such strings. What an event does to a mission, and the random
choices it makes from the run's seed, live in ``sitl.batch.timeline``. ``PRESETS``
names the issue's four dynamic scenarios (and two more), appended to a base
scenario's name: ``priority+lost``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

from agentd.model.mission import Point, Polygon
from sitl.batch.errors import ScenarioError

MAX_EVENTS = 100  # per scenario
MAX_STEP = 10_000_000
MAX_NEW_TARGETS = 500
MAX_RATE = 1e3  # events per second: anything above is a typo (the mission bounds it by 1 / step_s)
MAX_COORD = 1e7  # metres from the origin

PRESETS: dict[str, str] = {
    "lost": "lost@0.3",  # the highest-numbered vehicle is lost at 30% of the horizon
    "added": "add@0.4:25%",  # 25% more targets at 40%
    "zone": "nfz@0.3",  # a no-fly band across the middle, with a gap, at 30%
    "swap": "swap@0.5",  # priorities swapped at 50%
    "joined": "join@0.3",  # one more vehicle, starting at the first vehicle's home, at 30%
    "removed": "remove@0.4:25%",  # a quarter of the targets withdrawn at 40%
}


def _fail(what: str, message: str) -> None:
    raise ScenarioError(f"event {what}: {message}")


@dataclass(frozen=True, kw_only=True)
class When:
    """When an event happens: a fraction of the horizon in [0, 1), or a step."""

    fraction: float | None = None
    step: int | None = None

    def __post_init__(self) -> None:
        if (self.fraction is None) == (self.step is None):
            raise ScenarioError("an event time is either a fraction of the horizon or a step, not both or neither")
        if self.fraction is not None and not (isinstance(self.fraction, (int, float)) and not isinstance(self.fraction, bool)
                                              and math.isfinite(self.fraction) and 0.0 <= self.fraction < 1.0):
            raise ScenarioError(f"an event's fraction of the horizon must be in [0, 1), got {self.fraction!r}")
        if self.step is not None and not (isinstance(self.step, int) and not isinstance(self.step, bool)
                                          and 0 <= self.step <= MAX_STEP):
            raise ScenarioError(f"an event's step must be an integer in [0, {MAX_STEP}], got {self.step!r}")

    def resolve(self, horizon: int) -> int:
        """The step this event happens at in a run of ``horizon`` steps."""
        step = int(math.floor(self.fraction * horizon + 1e-9)) if self.fraction is not None else self.step
        assert step is not None
        if step >= horizon:
            raise ScenarioError(f"an event at step {step} never happens in a run of {horizon} steps")
        return step

    def spec(self) -> str:
        return repr(float(self.fraction)) if self.fraction is not None else str(self.step)


@dataclass(frozen=True, kw_only=True)
class Event:
    """Base of every event: when it happens."""

    KIND: ClassVar[str] = ""
    when: When

    def spec(self) -> str:
        """The event in the short syntax (parsing it gives the event back)."""
        args = self._args()
        return f"{self.KIND}@{self.when.spec()}" + "".join(f":{a}" for a in args)

    def _args(self) -> list[str]:
        return []


def _vehicle_id(what: str, vid: int | None) -> None:
    if vid is not None and not (isinstance(vid, int) and not isinstance(vid, bool) and 1 <= vid <= 255):
        _fail(what, f"a vehicle id is a MAVLink system id in [1, 255], got {vid!r}")


def _point(what: str, p: Point) -> None:
    if len(p) != 2 or not all(isinstance(c, (int, float)) and math.isfinite(c) and abs(c) <= MAX_COORD for c in p):
        _fail(what, f"a point is two finite coordinates within {MAX_COORD:g} m, got {p!r}")


def _amount(what: str, count: int, share: float) -> None:
    if (count > 0) == (share > 0):
        _fail(what, "give either a number of targets or a share of them (25%), exactly one")
    if not 0 <= count <= MAX_NEW_TARGETS:
        _fail(what, f"the number of targets must be in [1, {MAX_NEW_TARGETS}], got {count}")
    if not (math.isfinite(share) and 0 <= share <= 4.0):
        _fail(what, f"the share of targets must be in (0%, 400%], got {share * 100:g}%")


def _amount_arg(count: int, share: float) -> str:
    return str(count) if count else f"{share * 100:g}%"


@dataclass(frozen=True, kw_only=True)
class VehicleLost(Event):
    """A vehicle stops flying and observing (crash, link loss, RTL); ``None``: the highest-numbered live one."""

    KIND: ClassVar[str] = "lost"
    vehicle: int | None = None

    def __post_init__(self) -> None:
        _vehicle_id("lost", self.vehicle)

    def _args(self) -> list[str]:
        return [] if self.vehicle is None else [str(self.vehicle)]


@dataclass(frozen=True, kw_only=True)
class VehicleJoined(Event):
    """A vehicle joins at its home (``None``: the next unused id, the first vehicle's home)."""

    KIND: ClassVar[str] = "join"
    vehicle: int | None = None
    home: Point | None = None

    def __post_init__(self) -> None:
        _vehicle_id("join", self.vehicle)
        if self.home is not None:
            _point("join", self.home)
            if self.vehicle is None:
                _fail("join", "a home needs the vehicle's id too (join@0.3:5:20,20)")

    def _args(self) -> list[str]:
        out = [] if self.vehicle is None else [str(self.vehicle)]
        return out + ([f"{self.home[0]:g},{self.home[1]:g}"] if self.home is not None else [])


@dataclass(frozen=True, kw_only=True)
class TargetsAdded(Event):
    """``count`` new targets, or ``share`` × the targets present, at seeded free positions in the ROI."""

    KIND: ClassVar[str] = "add"
    count: int = 0
    share: float = 0.0

    def __post_init__(self) -> None:
        _amount("add", self.count, self.share)

    def _args(self) -> list[str]:
        return [_amount_arg(self.count, self.share)]


@dataclass(frozen=True, kw_only=True)
class TargetsRemoved(Event):
    """The targets ``ids``, or ``count`` / ``share`` of those present chosen by the seed, are withdrawn."""

    KIND: ClassVar[str] = "remove"
    count: int = 0
    share: float = 0.0
    ids: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.ids:
            if self.count or self.share:
                _fail("remove", "give target ids or an amount, not both")
            if len(set(self.ids)) != len(self.ids) or not all(isinstance(i, str) and i for i in self.ids):
                _fail("remove", f"target ids must be distinct non-empty names, got {list(self.ids)}")
        else:
            _amount("remove", self.count, self.share)

    def _args(self) -> list[str]:
        return [",".join(self.ids)] if self.ids else [_amount_arg(self.count, self.share)]


@dataclass(frozen=True, kw_only=True)
class ZoneAppeared(Event):
    """A no-fly zone (``nfz``) or threat appears; no ``polygon``: a band across the middle with a gap (seeded)."""

    KIND: ClassVar[str] = "zone"
    kind: Literal["nfz", "threat"] = "nfz"
    polygon: Polygon | None = None
    penalty: float = 1.0  # threats only: utility per metre flown inside

    def __post_init__(self) -> None:
        if self.kind not in ("nfz", "threat"):
            _fail("zone", f"kind must be 'nfz' or 'threat', got {self.kind!r}")
        if self.polygon is not None:
            if not 3 <= len(self.polygon) <= 1000:
                _fail(self.kind, f"a polygon needs 3 to 1000 points, got {len(self.polygon)}")
            for p in self.polygon:
                _point(self.kind, p)
        if not (math.isfinite(self.penalty) and 0 <= self.penalty <= 1e6):
            _fail(self.kind, f"penalty must be in [0, 1e6], got {self.penalty!r}")

    def spec(self) -> str:
        args = [] if self.polygon is None else [" ".join(f"{x:g},{y:g}" for x, y in self.polygon)]
        if self.kind == "threat" and self.penalty != 1.0:
            args += ["band"] if self.polygon is None else []
            args.append(f"{self.penalty:g}")
        return f"{self.kind}@{self.when.spec()}" + "".join(f":{a}" for a in args)


@dataclass(frozen=True, kw_only=True)
class RatesChanged(Event):
    """From this step on, target ``id`` has P_E ``value`` (events per second), for each pair."""

    KIND: ClassVar[str] = "pe"
    rates: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if not self.rates:
            _fail("pe", "give at least one target=value pair")
        ids = [i for i, _ in self.rates]
        if len(set(ids)) != len(ids):
            _fail("pe", f"each target at most once, got {ids}")
        for tid, v in self.rates:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= MAX_RATE):
                _fail("pe", f"P_E of {tid} must be in [0, {MAX_RATE:g}] per second, got {v!r}")

    def _args(self) -> list[str]:
        return [",".join(f"{tid}={v:g}" for tid, v in self.rates)]


@dataclass(frozen=True, kw_only=True)
class PrioritiesSwapped(Event):
    """The P_E ranking is reversed (the high targets become normal, as many others, chosen by the seed, high).

    When every target has the same P_E, ``count`` of them (default 15%) rise ten-fold instead.
    """

    KIND: ClassVar[str] = "swap"
    count: int | None = None

    def __post_init__(self) -> None:
        if self.count is not None and not (isinstance(self.count, int) and 1 <= self.count <= MAX_NEW_TARGETS):
            _fail("swap", f"count must be in [1, {MAX_NEW_TARGETS}], got {self.count!r}")

    def _args(self) -> list[str]:
        return [] if self.count is None else [str(self.count)]
