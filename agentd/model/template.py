"""The mission template: YAML (or any plain data) in, a validated ``Mission`` out.

``parse_mission`` is strict: an unknown key, a wrong type, a missing field or a
value out of range is one ``MissionError`` naming the source, the field path and
what was expected; a target or home that cannot be reached without crossing a
no-fly zone is an ``UnreachableError``. ``mission_to_dict`` is its inverse, so
the GCS and the daemon ship missions as plain maps. The format is documented in
docs/MISSION.md.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from typing import Any, TypeVar

import yaml
from shapely.geometry import Point as ShapelyPoint, Polygon as ShapelyPolygon
from shapely.validation import explain_validity

from agentd.errors import MissionError, UnreachableError
from agentd.model._schema import Reader, join
from agentd.model.geometry import EPSILON, Geometry
from agentd.model.mission import (
    CostModel,
    DsaConfig,
    NegotiationConfig,
    NegotiationKind,
    FuelConfig,
    GeoOrigin,
    Goal,
    GoalConfig,
    Mission,
    NoFlyZone,
    PiecewiseRate,
    PlannerConfig,
    Point,
    Polygon,
    Rank,
    Target,
    Threat,
    Vehicle,
)

REQUIRED = ("name", "origin", "roi", "targets", "vehicles", "v0")
OPTIONAL = (
    "revision", "altitude_m", "altitude_step_m", "roi_holes", "no_fly_zones", "threats", "nfz_margin_m",
    "t_obs", "step_s", "t_w", "epoch_s", "beta", "dsa", "planner", "negotiation", "fuel", "goal",
)  # fmt: skip
DEFAULT_T_W_STEPS = 60
MAX_ALTITUDE_STEP_M = 100.0  # metres between two vehicles' layers; more is a typo, not a separation
T = TypeVar("T")


def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Read, parse and validate the mission template at ``path``."""
    source = os.fspath(path)
    try:
        with open(source, encoding="utf-8") as f:
            data = yaml.load(f, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError(f"cannot read the mission template: {e.strerror or e}", source=source) from e
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise MissionError(f"invalid YAML{where}: {problem}", source=source) from e
    return parse_mission(data, source=source)


def parse_mission(data: object, *, source: str) -> Mission:
    """Validate plain data (as from YAML or msgpack) into a ``Mission``."""
    r = Reader(source)
    d = r.mapping(data, "", required=REQUIRED, optional=OPTIONAL)
    step_s = r.number(d.get("step_s", 1.0), "step_s", low=0, low_open=True)
    t_w = _multiple(r, d.get("t_w", DEFAULT_T_W_STEPS * step_s), "t_w", step_s, positive=True)
    epoch_s = _multiple(r, d.get("epoch_s", step_s), "epoch_s", step_s, positive=True)
    if t_w < epoch_s:
        r.fail("t_w", f"expected a planning window at least one epoch long (epoch_s = {epoch_s:g} s), got {t_w:g}")
    roi = r.polygon(d["roi"], "roi")
    holes = _each(r, d, "roi_holes", r.polygon)
    _check_holes(r, roi, holes)
    no_fly_zones = _each(r, d, "no_fly_zones", lambda v, p: _no_fly_zone(r, v, p))
    threats = _each(r, d, "threats", lambda v, p: _threat(r, v, p))
    _unique(r, [("no_fly_zones", z.id) for z in no_fly_zones] + [("threats", t.id) for t in threats], "zone")
    targets = _each(r, d, "targets", lambda v, p: _target(r, v, p, step_s), min_len=1, what="target")
    _unique(r, [("targets", t.id) for t in targets], "target")
    vehicles = _each(r, d, "vehicles", lambda v, p: _vehicle(r, v, p), min_len=1, what="vehicle")
    _unique(r, [("vehicles", v.id) for v in vehicles], "vehicle")
    mission = Mission(
        name=r.string(d["name"], "name"),
        revision=r.integer(d.get("revision", 0), "revision", low=0),
        origin=_origin(r, d["origin"]),
        altitude_m=r.number(d.get("altitude_m", 50.0), "altitude_m", low=0, low_open=True),
        roi=roi,
        roi_holes=holes,
        targets=targets,
        no_fly_zones=no_fly_zones,
        threats=threats,
        vehicles=vehicles,
        t_obs=_multiple(r, d.get("t_obs", step_s), "t_obs", step_s, positive=False),
        v0=r.number(d["v0"], "v0", low=0, low_open=True),
        step_s=step_s,
        t_w=t_w,
        epoch_s=epoch_s,
        beta=r.number(d.get("beta", 0.8), "beta", low=0, low_open=True, high=1),
        dsa=_dsa(r, d.get("dsa", {})),
        planner=_planner(r, d.get("planner", {})),
        negotiation=_negotiation(r, d.get("negotiation", {})),
        fuel=_fuel(r, d.get("fuel", {})),
        goal=_goal(r, d.get("goal", {})),
        nfz_margin_m=r.number(d.get("nfz_margin_m", 0.0), "nfz_margin_m", low=0),
        altitude_step_m=r.number(d.get("altitude_step_m", 5.0), "altitude_step_m", low=0, high=MAX_ALTITUDE_STEP_M),
    )
    _check_placement(r, mission)
    return mission


def mission_to_dict(m: Mission) -> dict[str, Any]:
    """Plain data (lists, maps, numbers, strings) that ``parse_mission`` turns back into ``m``."""
    pts = lambda poly: [list(p) for p in poly]  # noqa: E731
    goal: dict[str, Any] = {"kind": m.goal.kind.value}
    if m.goal.kind is Goal.WEIGHTED:  # the weights mean nothing for the other goals
        goal.update(w_eci=m.goal.w_eci, w_time=m.goal.w_time, w_threat=m.goal.w_threat)
    return {
        "name": m.name,
        "revision": m.revision,
        "origin": {"lat": m.origin.lat, "lon": m.origin.lon, "alt": m.origin.alt},
        "altitude_m": m.altitude_m,
        "roi": pts(m.roi),
        "roi_holes": [pts(h) for h in m.roi_holes],
        "targets": [
            {
                "id": t.id,
                "position": list(t.position),
                "p_e": _rate_to_data(t.p_e),
                "cost": {"kind": t.cost.kind, "c": t.cost.c},
            }
            for t in m.targets
        ],
        "no_fly_zones": [{"id": z.id, "polygon": pts(z.polygon)} for z in m.no_fly_zones],
        "threats": [{"id": t.id, "polygon": pts(t.polygon), "penalty": t.penalty} for t in m.threats],
        "nfz_margin_m": m.nfz_margin_m,
        "altitude_step_m": m.altitude_step_m,
        "vehicles": [{"id": v.id, "home": list(v.home)} for v in m.vehicles],
        "t_obs": m.t_obs,
        "v0": m.v0,
        "step_s": m.step_s,
        "t_w": m.t_w,
        "epoch_s": m.epoch_s,
        "beta": m.beta,
        "dsa": {"p": m.dsa.p, "n_neg": m.dsa.n_neg, "round_timeout_s": m.dsa.round_timeout_s},
        "planner": {"rank": m.planner.rank.value},
        "negotiation": {"kind": m.negotiation.kind.value},
        "fuel": {"capacity": m.fuel.capacity, "burn_per_m": m.fuel.burn_per_m, "f_min": m.fuel.f_min},
        "goal": goal,
    }


def _rate_to_data(rate: PiecewiseRate) -> float | list[list[float]]:
    if len(rate.values) == 1:
        return rate.values[0]
    return [[s, v] for s, v in zip(rate.starts, rate.values)]


def parse_no_fly_zone(data: object, *, source: str, path: str = "") -> NoFlyZone:
    """One no-fly zone ``{id, polygon}`` (also what a GCS ``nfz add`` command carries)."""
    return _no_fly_zone(Reader(source), data, path)


def parse_threat(data: object, *, source: str, path: str = "") -> Threat:
    """One threat ``{id, polygon, penalty}`` (also what a GCS ``threat add`` command carries)."""
    return _threat(Reader(source), data, path)


def parse_zone_id(data: object, *, source: str, path: str = "") -> str:
    """The ``{id}`` a GCS ``nfz remove`` / ``threat remove`` command carries."""
    r = Reader(source)
    d = r.mapping(data, path, required=("id",))
    return r.string(d["id"], join(path, "id"))


# -- the parts ----------------------------------------------------------------------


def _each(
    r: Reader, d: dict[str, Any], key: str, read: Callable[[Any, str], T], *, min_len: int = 0, what: str = "item"
) -> tuple[T, ...]:
    """Read every item of the list ``d[key]`` (missing means empty) with ``read(value, path)``."""
    items = r.sequence(d.get(key, []), key, min_len=min_len, what=what)
    return tuple(read(v, join(key, i)) for i, v in enumerate(items))


def _origin(r: Reader, value: object) -> GeoOrigin:
    d = r.mapping(value, "origin", required=("lat", "lon"), optional=("alt",))
    return GeoOrigin(
        lat=r.number(d["lat"], "origin.lat", low=-90, high=90),
        lon=r.number(d["lon"], "origin.lon", low=-180, high=180),
        alt=r.number(d.get("alt", 0.0), "origin.alt"),
    )


def _multiple(r: Reader, value: object, path: str, step_s: float, *, positive: bool) -> float:
    x = r.number(value, path, low=0, low_open=positive)
    k = round(x / step_s)
    if abs(x - k * step_s) > 1e-9 * max(1.0, abs(x)):
        r.fail(path, f"expected a whole number of steps (a multiple of step_s = {step_s:g} s), got {x:g}")
    return x


def _no_fly_zone(r: Reader, value: object, path: str) -> NoFlyZone:
    d = r.mapping(value, path, required=("id", "polygon"))
    return NoFlyZone(id=r.string(d["id"], join(path, "id")), polygon=r.polygon(d["polygon"], join(path, "polygon")))


def _threat(r: Reader, value: object, path: str) -> Threat:
    d = r.mapping(value, path, required=("id", "polygon"), optional=("penalty",))
    return Threat(
        id=r.string(d["id"], join(path, "id")),
        polygon=r.polygon(d["polygon"], join(path, "polygon")),
        penalty=r.number(d.get("penalty", 1.0), join(path, "penalty"), low=0),
    )


def _target(r: Reader, value: object, path: str, step_s: float) -> Target:
    d = r.mapping(value, path, required=("id", "position", "p_e"), optional=("cost",))
    return Target(
        id=r.string(d["id"], join(path, "id")),
        position=r.point(d["position"], join(path, "position")),
        p_e=_rate(r, d["p_e"], join(path, "p_e"), step_s),
        cost=_cost(r, d.get("cost", {}), join(path, "cost")),
    )


def _rate(r: Reader, value: object, path: str, step_s: float) -> PiecewiseRate:
    # a probability per step can be at most 1, so the density is at most 1 / step_s
    if not isinstance(value, (list, tuple)):
        return PiecewiseRate(starts=(0.0,), values=(r.number(value, path, low=0, high=1 / step_s),))
    pieces = r.sequence(value, path, min_len=1, what="[start_s, value] piece")
    starts: list[float] = []
    values: list[float] = []
    for i, piece in enumerate(pieces):
        here = join(path, i)
        if not isinstance(piece, (list, tuple)) or len(piece) != 2:
            r.fail(here, f"expected a piece [start_s, value], got {piece!r}")
        start = _multiple(r, piece[0], join(here, 0), step_s, positive=False)
        if i == 0 and start != 0:
            r.fail(join(here, 0), f"expected the first piece to start at 0, got {start:g}")
        if starts and start <= starts[-1]:
            r.fail(join(here, 0), f"expected starts to increase strictly, got {start:g} after {starts[-1]:g}")
        starts.append(start)
        values.append(r.number(piece[1], join(here, 1), low=0, high=1 / step_s))
    return PiecewiseRate(starts=tuple(starts), values=tuple(values))


def _cost(r: Reader, value: object, path: str) -> CostModel:
    d = r.mapping(value, path, optional=("kind", "c"))
    kind = r.choice(d.get("kind", "constant"), join(path, "kind"), ("constant", "linear"))
    c = r.number(d.get("c", 1.0), join(path, "c"), low=0, low_open=True)
    return CostModel(kind=kind, c=c)  # type: ignore[arg-type]


def _vehicle(r: Reader, value: object, path: str) -> Vehicle:
    d = r.mapping(value, path, required=("id", "home"))
    # the id doubles as the MAVLink system id, which is one byte and never 0
    ident = r.integer(d["id"], join(path, "id"), low=1, high=255)
    return Vehicle(id=ident, home=r.point(d["home"], join(path, "home")))


def _dsa(r: Reader, value: object) -> DsaConfig:
    d = r.mapping(value, "dsa", optional=("p", "n_neg", "round_timeout_s"))
    return DsaConfig(
        p=r.number(d.get("p", 0.3), "dsa.p", low=0, high=1),
        n_neg=r.integer(d.get("n_neg", 3), "dsa.n_neg", low=1),
        round_timeout_s=r.number(d.get("round_timeout_s", 0.2), "dsa.round_timeout_s", low=0, low_open=True),
    )


def _negotiation(r: Reader, value: object) -> NegotiationConfig:
    d = r.mapping(value, "negotiation", optional=("kind",))
    kinds = [k.value for k in NegotiationKind]
    return NegotiationConfig(kind=NegotiationKind(r.choice(d.get("kind", "patrol"), "negotiation.kind", kinds)))


def _planner(r: Reader, value: object) -> PlannerConfig:
    d = r.mapping(value, "planner", optional=("rank",))
    return PlannerConfig(rank=Rank(r.choice(d.get("rank", "total"), "planner.rank", [k.value for k in Rank])))


def _fuel(r: Reader, value: object) -> FuelConfig:
    d = r.mapping(value, "fuel", optional=("capacity", "burn_per_m", "f_min"))
    fuel = FuelConfig(
        capacity=r.number(d.get("capacity", 100.0), "fuel.capacity", low=0),
        burn_per_m=r.number(d.get("burn_per_m", 0.0), "fuel.burn_per_m", low=0),
        f_min=r.number(d.get("f_min", 0.0), "fuel.f_min", low=0),
    )
    if fuel.f_min > fuel.capacity:
        r.fail("fuel.f_min", f"expected a reserve no larger than fuel.capacity ({fuel.capacity:g}), got {fuel.f_min:g}")
    return fuel


def _goal(r: Reader, value: object) -> GoalConfig:
    weights = ("w_eci", "w_time", "w_threat")
    d = r.mapping(value, "goal", optional=("kind", *weights))
    kind = Goal(r.choice(d.get("kind", "min_eci"), "goal.kind", [g.value for g in Goal]))
    if kind is not Goal.WEIGHTED:
        for w in weights:
            if w in d:
                r.fail(join("goal", w), f"weights apply only to kind: weighted (kind is {kind.value})")
        return GoalConfig(kind=kind)
    w = {k: r.number(d.get(k, 1.0 if k == "w_eci" else 0.0), join("goal", k), low=0) for k in weights}
    if not any(w.values()):
        r.fail("goal", "expected at least one weight > 0 for kind: weighted")
    return GoalConfig(kind=kind, **w)


def _unique(r: Reader, items: list[tuple[str, object]], what: str) -> None:
    seen: dict[object, str] = {}
    counters: dict[str, int] = {}
    for field, ident in items:
        i = counters[field] = counters.get(field, -1) + 1
        here = f"{field}[{i}].id"
        if ident in seen:
            r.fail(here, f"expected a unique {what} id, {ident!r} is already used by {seen[ident]}")
        seen[ident] = here


def _check_holes(r: Reader, roi: Polygon, holes: tuple[Polygon, ...]) -> None:
    outer = ShapelyPolygon(roi)
    for i, h in enumerate(holes):
        if not ShapelyPolygon(h).within(outer):
            r.fail(join("roi_holes", i), "expected a hole that lies inside the roi")
    whole = ShapelyPolygon(roi, holes)
    if not whole.is_valid:
        r.fail("roi_holes", f"expected holes that neither overlap nor share an edge: {explain_validity(whole)}")


def _check_placement(r: Reader, m: Mission) -> None:
    """Every target and home lies in free space, all in one connected part of it."""
    geometry = Geometry.from_mission(m)
    places = [(join(join("vehicles", i), "home"), v.home) for i, v in enumerate(m.vehicles)]
    places += [(join(join("targets", i), "position"), t.position) for i, t in enumerate(m.targets)]
    for path, p in places:
        if not geometry.is_free(p):
            r.fail(path, f"expected a point in free space: {_why_not_free(m, p)}")
    ref_path, ref = places[0]
    for path, p in places[1:]:
        if not geometry.reachable(ref, p):
            why = "without crossing a no-fly zone or its margin"
            r.fail(path, f"point {list(p)} cannot be reached from {ref_path} {list(ref)} {why}", UnreachableError)


def _why_not_free(m: Mission, p: Point) -> str:
    pt = ShapelyPoint(p)
    if ShapelyPolygon(m.roi).distance(pt) > EPSILON:
        return f"{list(p)} is outside the roi"
    for i, h in enumerate(m.roi_holes):
        if ShapelyPolygon(h).contains(pt):
            return f"{list(p)} is inside roi_holes[{i}]"
    inside = [z for z in m.no_fly_zones if ShapelyPolygon(z.polygon).contains(pt)]
    if inside:
        return f"{list(p)} is inside no-fly zone {inside[0].id!r}"
    if not m.no_fly_zones:
        return f"{list(p)} is not inside the roi"
    nearest = min(m.no_fly_zones, key=lambda z: ShapelyPolygon(z.polygon).distance(pt))
    gap = ShapelyPolygon(nearest.polygon).distance(pt)
    return f"{list(p)} is {gap:.3g} m from no-fly zone {nearest.id!r}, inside its {m.nfz_margin_m:g} m safety margin"


_SafeLoader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml is ~10x faster


class _Loader(_SafeLoader):  # type: ignore[valid-type,misc]
    """SafeLoader that reads 1e-4 as a number (YAML 1.2) and rejects duplicate keys."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
            if key != "<<" and isinstance(key, (str, int, float, bool)) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep=deep)  # type: ignore[no-untyped-call]


_Loader.add_implicit_resolver(  # type: ignore[no-untyped-call]
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)
