"""The mission template: YAML (or any plain data) in, a validated ``Mission`` out.

``parse_mission`` is strict: an unknown key, a wrong type, a missing field or a
value out of range (``agentd.model.bounds``) is a ``MissionError`` naming the
source, the line, the field path and what was expected, every problem of a
document reported at once (``MissionErrors``); a target or home that cannot be
reached without crossing a no-fly zone is an ``UnreachableError``. The
cross-field and placement rules are in ``_checks.py``, the safe YAML reader in
``_yaml.py``. ``mission_to_dict`` is its inverse, so
the GCS and the daemon ship missions as plain maps. The format is documented in
docs/MISSION.md.
"""

from __future__ import annotations

import base64
import binascii
import os
from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from agentd.model._checks import check_horizon, check_holes, check_placement, check_sizes, check_times, unique
from agentd.model._schema import MAX_NAME_CHARS, Reader, _Skip, describe, join, short
from agentd.model._yaml import read_document, read_file
from agentd.model.bounds import (DEFAULT_T_W_STEPS, MAX_ALTITUDE_M, MAX_FUEL, MAX_MISSION_S, MAX_N_NEG,
                                 MAX_RATE_PIECES, MAX_REVISION, MAX_SPEED_MPS, MAX_STEP_S, MAX_TARGETS,
                                 MAX_VEHICLES, MAX_WEIGHT, MAX_WINDOW_STEPS, MAX_ZONES)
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
KEY_SCHEME = "ed25519"  # a vehicle's key in the template: ed25519:<base64 of the 32 raw bytes>
KEY_BYTES = 32
MAX_ALTITUDE_STEP_M = 100.0  # metres between two vehicles' layers; more is a typo, not a separation
T = TypeVar("T")

def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Read, parse and validate the mission template at ``path`` (every problem in one MissionError)."""
    source = os.fspath(path)
    data, lines = read_document(read_file(source), source)
    return parse_mission(data, source=source, lines=lines)


def parse_mission(data: object, *, source: str, lines: Mapping[str, int] | None = None) -> Mission:
    """Validate plain data (as from YAML or msgpack) into a ``Mission``; ``lines`` maps field paths to lines."""
    r = Reader(source, lines)
    mission = r.run(lambda: _mission(r, data))
    r.run(lambda: check_placement(r, mission))  # the map needs valid shapes: only once they all are
    return mission


def _mission(r: Reader, data: object) -> Mission:
    d = r.mapping(data, "", required=REQUIRED, optional=OPTIONAL)
    g = r.guard
    step_s = g(lambda: r.number(d.get("step_s", 1.0), "step_s", low=0, low_open=True, high=MAX_STEP_S), None)
    step = step_s or 1.0
    t_w = g(lambda: _multiple(r, d.get("t_w", DEFAULT_T_W_STEPS * step), "t_w", step_s, positive=True,
                              high=MAX_WINDOW_STEPS * step), None)
    epoch_s = g(lambda: _multiple(r, d.get("epoch_s", step), "epoch_s", step_s, positive=True), None)
    t_obs = g(lambda: _multiple(r, d.get("t_obs", step), "t_obs", step_s, positive=False), None)
    v0 = g(lambda: r.number(d["v0"], "v0", low=0, low_open=True, high=MAX_SPEED_MPS), None)
    roi = g(lambda: r.polygon(d["roi"], "roi"), None)
    holes = g(lambda: _each(r, d, "roi_holes", r.polygon, max_len=MAX_ZONES, what="hole"), None)
    if roi is not None and holes is not None:
        g(lambda: check_holes(r, roi, holes), None)
    no_fly_zones = g(lambda: _each(r, d, "no_fly_zones", lambda v, p: _no_fly_zone(r, v, p), max_len=MAX_ZONES,
                                   what="zone"), None)
    threats = g(lambda: _each(r, d, "threats", lambda v, p: _threat(r, v, p), max_len=MAX_ZONES, what="zone"), None)
    if no_fly_zones is not None and threats is not None:
        unique(r, [("no_fly_zones", z.id) for z in no_fly_zones] + [("threats", t.id) for t in threats], "zone")
    targets = g(lambda: _each(r, d, "targets", lambda v, p: _target(r, v, p, step_s), min_len=1,
                              max_len=MAX_TARGETS, what="target"), None)
    if targets is not None:
        unique(r, [("targets", t.id) for t in targets], "target")
    vehicles = g(lambda: _each(r, d, "vehicles", lambda v, p: _vehicle(r, v, p), min_len=1,
                               max_len=MAX_VEHICLES, what="vehicle"), None)
    if vehicles is not None:
        unique(r, [("vehicles", v.id) for v in vehicles], "vehicle")
        _check_keys(r, vehicles)
    dsa = g(lambda: _dsa(r, d.get("dsa", {}), epoch_s), None)
    fields = dict(
        name=g(lambda: r.string(d["name"], "name", max_len=MAX_NAME_CHARS), None),
        revision=g(lambda: r.integer(d.get("revision", 0), "revision", low=0, high=MAX_REVISION), None),
        origin=g(lambda: _origin(r, d["origin"]), None),
        altitude_m=g(lambda: r.number(d.get("altitude_m", 50.0), "altitude_m", low=0, low_open=True,
                                      high=MAX_ALTITUDE_M), None),
        beta=g(lambda: r.number(d.get("beta", 0.8), "beta", low=0, low_open=True, high=1), None),
        planner=g(lambda: _planner(r, d.get("planner", {})), None),
        negotiation=g(lambda: _negotiation(r, d.get("negotiation", {})), None),
        altitude_step_m=g(lambda: r.number(d.get("altitude_step_m", 5.0), "altitude_step_m", low=0,
                                           high=MAX_ALTITUDE_STEP_M), None),
        fuel=g(lambda: _fuel(r, d.get("fuel", {})), None),
        goal=g(lambda: _goal(r, d.get("goal", {})), None),
        nfz_margin_m=g(lambda: r.number(d.get("nfz_margin_m", 0.0), "nfz_margin_m", low=0, high=10_000), None),
    )
    if t_w is not None and epoch_s is not None:
        g(lambda: check_times(r, t_w, epoch_s, t_obs, dsa), None)
    parts = (roi, holes, no_fly_zones, threats, targets, vehicles)
    if all(p is not None for p in parts):
        g(lambda: check_sizes(r, roi, holes, no_fly_zones, threats), None)
        if v0 is not None and t_w is not None and t_obs is not None:
            g(lambda: check_horizon(r, roi, targets, v0, t_w, t_obs, epoch_s or step, step), None)
    r.need(step_s, t_w, epoch_s, t_obs, v0, dsa, *parts, *fields.values())
    if r.failed:
        raise _Skip
    return Mission(roi=roi, roi_holes=holes, targets=targets, no_fly_zones=no_fly_zones, threats=threats,
                   vehicles=vehicles, t_obs=t_obs, v0=v0, step_s=step_s, t_w=t_w, epoch_s=epoch_s, dsa=dsa,
                   **fields)  # type: ignore[arg-type]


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
        "vehicles": [{"id": v.id, "home": list(v.home), **({"key": vehicle_key_text(v.key)} if v.key else {})}
                     for v in m.vehicles],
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
    r = Reader(source)
    return r.run(lambda: _no_fly_zone(r, data, path))


def parse_threat(data: object, *, source: str, path: str = "") -> Threat:
    """One threat ``{id, polygon, penalty}`` (also what a GCS ``threat add`` command carries)."""
    r = Reader(source)
    return r.run(lambda: _threat(r, data, path))


def parse_goal(data: object, *, source: str) -> GoalConfig:
    """The ``{kind, w_eci, w_time, w_threat}`` of a template's ``goal`` (also what a GCS ``goal`` command carries)."""
    r = Reader(source)
    return r.run(lambda: _goal(r, data))


def parse_zone_id(data: object, *, source: str, path: str = "") -> str:
    """The ``{id}`` a GCS ``nfz remove`` / ``threat remove`` command carries."""
    r = Reader(source)

    def read() -> str:
        d = r.mapping(data, path, required=("id",))
        return r.string(d["id"], join(path, "id"))

    return r.run(read)


# -- the parts ----------------------------------------------------------------------


def _each(
    r: Reader, d: dict[str, Any], key: str, read: Callable[[Any, str], T], *, min_len: int = 0,
    max_len: int = 10_000, what: str = "item",
) -> tuple[T, ...]:
    """Read every item of the list ``d[key]`` (missing means empty) with ``read(value, path)``."""
    items = r.sequence(d.get(key, []), key, min_len=min_len, max_len=max_len, what=what)
    return tuple(r.each(items, key, read))


def _origin(r: Reader, value: object) -> GeoOrigin:
    d = r.mapping(value, "origin", required=("lat", "lon"), optional=("alt",))
    lat = r.guard(lambda: r.number(d["lat"], "origin.lat", low=-90, high=90), None)
    lon = r.guard(lambda: r.number(d["lon"], "origin.lon", low=-180, high=180), None)
    alt = r.number(d.get("alt", 0.0), "origin.alt", low=-500, high=MAX_ALTITUDE_M)  # the Dead Sea is at -430 m
    r.need(lat, lon)
    return GeoOrigin(lat=lat, lon=lon, alt=alt)  # type: ignore[arg-type]


def _multiple(
    r: Reader, value: object, path: str, step_s: float | None, *, positive: bool, high: float = MAX_MISSION_S
) -> float:
    """A duration >= 0 (> 0 if ``positive``) and <= ``high`` that is a whole number of steps."""
    x = r.number(value, path, low=0, low_open=positive, high=high)
    if step_s is None:  # step_s itself is wrong (and reported): no multiple to check against
        return x
    k = round(x / step_s)
    if abs(x - k * step_s) > 1e-9 * max(1.0, abs(x)):
        r.fail(path, f"expected a whole number of steps (a multiple of step_s = {step_s:g} s), got {x:g}")
    return x


def _no_fly_zone(r: Reader, value: object, path: str) -> NoFlyZone:
    d = r.mapping(value, path, required=("id", "polygon"))
    ident = r.guard(lambda: r.string(d["id"], join(path, "id")), None)
    polygon = r.polygon(d["polygon"], join(path, "polygon"))
    r.need(ident)
    return NoFlyZone(id=ident, polygon=polygon)  # type: ignore[arg-type]


def _threat(r: Reader, value: object, path: str) -> Threat:
    d = r.mapping(value, path, required=("id", "polygon"), optional=("penalty",))
    ident = r.guard(lambda: r.string(d["id"], join(path, "id")), None)
    polygon = r.guard(lambda: r.polygon(d["polygon"], join(path, "polygon")), None)
    penalty = r.number(d.get("penalty", 1.0), join(path, "penalty"), low=0, high=MAX_WEIGHT)
    r.need(ident, polygon)
    return Threat(id=ident, polygon=polygon, penalty=penalty)  # type: ignore[arg-type]


def _target(r: Reader, value: object, path: str, step_s: float | None) -> Target:
    d = r.mapping(value, path, required=("id", "position", "p_e"), optional=("cost",))
    ident = r.guard(lambda: r.string(d["id"], join(path, "id")), None)
    position = r.guard(lambda: r.point(d["position"], join(path, "position")), None)
    p_e = r.guard(lambda: _rate(r, d["p_e"], join(path, "p_e"), step_s), None)
    cost = _cost(r, d.get("cost", {}), join(path, "cost"))
    r.need(ident, position, p_e)
    return Target(id=ident, position=position, p_e=p_e, cost=cost)  # type: ignore[arg-type]


def _rate(r: Reader, value: object, path: str, step_s: float | None) -> PiecewiseRate:
    # a probability per step can be at most 1, so the density is at most 1 / step_s
    top = 1 / (step_s or MAX_STEP_S)
    if not isinstance(value, (list, tuple)):
        return PiecewiseRate(starts=(0.0,), values=(r.number(value, path, low=0, high=top),))
    pieces = r.sequence(value, path, min_len=1, max_len=MAX_RATE_PIECES, what="[start_s, value] piece")
    starts: list[float] = []
    values: list[float] = []
    for i, piece in enumerate(pieces):
        here = join(path, i)
        if not isinstance(piece, (list, tuple)) or len(piece) != 2:
            r.fail(here, f"expected a piece [start_s, value], got {describe(piece)}")
        start = _multiple(r, piece[0], join(here, 0), step_s, positive=False)
        if i == 0 and start != 0:
            r.fail(join(here, 0), f"expected the first piece to start at 0, got {start:g}")
        if starts and start <= starts[-1]:
            r.fail(join(here, 0), f"expected starts to increase strictly, got {start:g} after {starts[-1]:g}")
        starts.append(start)
        values.append(r.number(piece[1], join(here, 1), low=0, high=top))
    return PiecewiseRate(starts=tuple(starts), values=tuple(values))


def _cost(r: Reader, value: object, path: str) -> CostModel:
    d = r.mapping(value, path, optional=("kind", "c"))
    kind = r.guard(lambda: r.choice(d.get("kind", "constant"), join(path, "kind"), ("constant", "linear")), None)
    c = r.number(d.get("c", 1.0), join(path, "c"), low=0, low_open=True, high=MAX_WEIGHT)
    r.need(kind)
    return CostModel(kind=kind, c=c)  # type: ignore[arg-type]


def _vehicle(r: Reader, value: object, path: str) -> Vehicle:
    d = r.mapping(value, path, required=("id", "home"), optional=("key",))
    # the id doubles as the MAVLink system id, which is one byte and never 0
    ident = r.guard(lambda: r.integer(d["id"], join(path, "id"), low=1, high=255), None)
    key = r.guard(lambda: _vehicle_key(r, d["key"], join(path, "key")) if "key" in d else b"", None)
    home = r.point(d["home"], join(path, "home"))
    r.need(ident, key)
    return Vehicle(id=ident, home=home, key=key or None)  # type: ignore[arg-type]


def _vehicle_key(r: Reader, value: object, path: str) -> bytes:
    """``ed25519:<base64 of the 32 raw bytes>`` (what ``gcs keygen --vehicle N`` prints) as the raw key."""
    text = r.string(value, path, max_len=100)
    scheme, colon, encoded = text.partition(":")
    if not colon or scheme != KEY_SCHEME:
        r.fail(path, f"expected '{KEY_SCHEME}:<base64 of the 32-byte public key>' (gcs keygen --vehicle N prints it), "
               f"got {short(text)}")
    try:
        raw = base64.b64decode(encoded, validate=True)
    except (binascii.Error, ValueError):
        r.fail(path, f"expected base64 after '{KEY_SCHEME}:', got {short(encoded)}")
    if len(raw) != KEY_BYTES:
        r.fail(path, f"expected a {KEY_BYTES}-byte Ed25519 public key, got {len(raw)} bytes")
    return raw


def vehicle_key_text(raw: bytes) -> str:
    """The template's form of a vehicle's raw public key (``ed25519:<base64>``)."""
    return f"{KEY_SCHEME}:{base64.b64encode(raw).decode('ascii')}"


def _check_keys(r: Reader, vehicles: tuple[Vehicle, ...]) -> None:
    """Keys for every vehicle or for none (a vehicle without one could be anyone); no key shared by two."""
    keyed = [i for i, v in enumerate(vehicles) if v.key is not None]
    if keyed and len(keyed) < len(vehicles):
        missing = [i for i, v in enumerate(vehicles) if v.key is None]
        for i in missing:
            r.guard(lambda i=i: r.fail(join(join("vehicles", i), "key"), f"expected a key for every vehicle or for "
                                       f"none: {len(keyed)} of {len(vehicles)} list one, vehicle {vehicles[i].id} "
                                       f"does not"), None)
    seen: dict[bytes, int] = {}
    for i in keyed:
        key = vehicles[i].key
        assert key is not None
        if key in seen:
            r.guard(lambda i=i, j=seen[key]: r.fail(join(join("vehicles", i), "key"), f"expected a key of its own, "
                                                    f"vehicle {vehicles[j].id} (vehicles[{j}]) lists the same one "
                                                    "(either could sign for the other)"), None)
        else:
            seen[key] = i


def _dsa(r: Reader, value: object, epoch_s: float | None) -> DsaConfig:
    d = r.mapping(value, "dsa", optional=("p", "n_neg", "round_timeout_s"))
    p = r.guard(lambda: r.number(d.get("p", 0.3), "dsa.p", low=0, high=1), None)
    n_neg = r.guard(lambda: r.integer(d.get("n_neg", 3), "dsa.n_neg", low=1, high=MAX_N_NEG), None)
    r.need(p, n_neg)
    # by default 0.2 s, or less when the epoch is too short to hold n_neg + 1 rounds of that
    default = 0.2 if epoch_s is None else min(0.2, epoch_s / (n_neg + 1))  # type: ignore[operator]
    timeout = r.number(d.get("round_timeout_s", default), "dsa.round_timeout_s", low=0, low_open=True, high=60)
    return DsaConfig(p=p, n_neg=n_neg, round_timeout_s=timeout)  # type: ignore[arg-type]


def _negotiation(r: Reader, value: object) -> NegotiationConfig:
    d = r.mapping(value, "negotiation", optional=("kind",))
    kinds = [k.value for k in NegotiationKind]
    return NegotiationConfig(kind=NegotiationKind(r.choice(d.get("kind", "patrol"), "negotiation.kind", kinds)))


def _planner(r: Reader, value: object) -> PlannerConfig:
    d = r.mapping(value, "planner", optional=("rank",))
    return PlannerConfig(rank=Rank(r.choice(d.get("rank", "total"), "planner.rank", [k.value for k in Rank])))


def _fuel(r: Reader, value: object) -> FuelConfig:
    d = r.mapping(value, "fuel", optional=("capacity", "burn_per_m", "f_min"))
    capacity = r.guard(lambda: r.number(d.get("capacity", 100.0), "fuel.capacity", low=0, high=MAX_FUEL), None)
    burn = r.guard(lambda: r.number(d.get("burn_per_m", 0.0), "fuel.burn_per_m", low=0, high=MAX_WEIGHT), None)
    f_min = r.number(d.get("f_min", 0.0), "fuel.f_min", low=0, high=MAX_FUEL)
    r.need(capacity, burn)
    if f_min > capacity:  # type: ignore[operator]
        r.fail("fuel.f_min", f"expected a reserve no larger than fuel.capacity ({capacity:g}), got {f_min:g}")
    return FuelConfig(capacity=capacity, burn_per_m=burn, f_min=f_min)  # type: ignore[arg-type]


def _goal(r: Reader, value: object) -> GoalConfig:
    weights = ("w_eci", "w_time", "w_threat")
    d = r.mapping(value, "goal", optional=("kind", *weights))
    kind = Goal(r.choice(d.get("kind", "min_eci"), "goal.kind", [g.value for g in Goal]))
    if kind is not Goal.WEIGHTED:
        for w in weights:
            if w in d:
                r.fail(join("goal", w), f"weights apply only to kind: weighted (kind is {kind.value})")
        return GoalConfig(kind=kind)
    w = {k: r.guard(lambda k=k: r.number(d.get(k, 1.0 if k == "w_eci" else 0.0), join("goal", k), low=0,
                                         high=MAX_WEIGHT), None) for k in weights}
    r.need(*w.values())
    if not any(w.values()):
        r.fail("goal", "expected at least one weight > 0 for kind: weighted")
    return GoalConfig(kind=kind, **w)  # type: ignore[arg-type]
