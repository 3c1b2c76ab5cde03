"""The mission template's rules that tie fields to each other and place points on the map.

Each takes the ``Reader`` collecting the document's errors and records every
failure it finds (``Reader.guard`` keeps going after one). Called by
``agentd.model.template`` once the fields they read are valid.
"""

from __future__ import annotations

import math

from shapely.geometry import Point as ShapelyPoint, Polygon as ShapelyPolygon
from shapely.validation import explain_validity

from agentd.errors import UnreachableError
from agentd.model._schema import Reader, join
from agentd.model.bounds import DEFAULT_T_W_STEPS, MAX_TOTAL_POINTS
from agentd.model.geometry import EPSILON, Geometry
from agentd.model.mission import DsaConfig, Mission, NoFlyZone, Point, Polygon, Target, Threat


def check_times(r: Reader, t_w: float, epoch_s: float, t_obs: float | None, dsa: DsaConfig | None) -> None:
    """The window holds an epoch and an observation; an epoch holds every negotiation round."""
    if t_w < epoch_s:
        r.guard(lambda: r.fail("t_w", f"expected a planning window at least one epoch long (epoch_s = "
                               f"{epoch_s:g} s), got {t_w:g}"), None)
    if t_obs is not None and t_obs > t_w:
        r.guard(lambda: r.fail("t_obs", f"expected an observation no longer than the planning window (t_w = "
                               f"{t_w:g} s), got {t_obs:g}"), None)
    if dsa is not None:
        rounds = dsa.n_neg + 1  # the N_neg rounds and the commit round
        if rounds * dsa.round_timeout_s > epoch_s:
            r.fail("dsa.round_timeout_s", f"expected the {rounds} rounds of an epoch (dsa.n_neg + the commit "
                   f"round) to fit in epoch_s = {epoch_s:g} s, i.e. at most {epoch_s / rounds:.3g} s each, "
                   f"got {dsa.round_timeout_s:g}")


def check_sizes(r: Reader, roi: Polygon, holes: tuple[Polygon, ...], nfz: tuple[NoFlyZone, ...],
                 threats: tuple[Threat, ...]) -> None:
    """Bound the vertices of every polygon together: free-space geometry grows with them."""
    total = len(roi) + sum(map(len, holes)) + sum(len(z.polygon) for z in nfz) + sum(len(t.polygon) for t in threats)
    if total > MAX_TOTAL_POINTS:
        r.fail("", f"expected at most {MAX_TOTAL_POINTS} polygon points in roi, roi_holes, no_fly_zones and "
               f"threats together, got {total}")


def check_horizon(r: Reader, roi: Polygon, targets: tuple[Target, ...], v0: float, t_w: float, t_obs: float,
                   epoch_s: float, step_s: float) -> None:
    """Refuse a window longer than any useful plan: one vehicle visiting every target over the longest leg."""
    xs, ys = [p[0] for p in roi], [p[1] for p in roi]
    longest_leg_s = math.hypot(max(xs) - min(xs), max(ys) - min(ys)) / v0
    # never below the default window: a small mission keeps the default whatever its size
    useful = max(epoch_s, DEFAULT_T_W_STEPS * step_s, (len(targets) + 1) * (longest_leg_s + t_obs))
    if t_w > useful:
        r.fail("t_w", f"expected a window no longer than a useful plan: {useful:.0f} s visits all "
               f"{len(targets)} targets one after another over the roi's diagonal at v0 = {v0:g} m/s; got {t_w:g}")


def unique(r: Reader, items: list[tuple[str, object]], what: str) -> None:
    seen: dict[object, str] = {}
    counters: dict[str, int] = {}
    for field, ident in items:
        i = counters[field] = counters.get(field, -1) + 1
        here = f"{field}[{i}].id"
        if ident in seen:
            r.guard(lambda: r.fail(here, f"expected a unique {what} id, {ident!r} is already used by {seen[ident]}"),
                    None)
        else:
            seen[ident] = here


def check_holes(r: Reader, roi: Polygon, holes: tuple[Polygon, ...]) -> None:
    outer = ShapelyPolygon(roi)
    for i, h in enumerate(holes):
        if not ShapelyPolygon(h).within(outer):
            r.guard(lambda: r.fail(join("roi_holes", i), "expected a hole that lies inside the roi"), None)
    if r.failed:
        return
    whole = ShapelyPolygon(roi, holes)
    if not whole.is_valid:
        r.fail("roi_holes", f"expected holes that neither overlap nor share an edge: {explain_validity(whole)}")



def check_placement(r: Reader, m: Mission) -> None:
    """Every target and home lies in free space, all in one connected part of it, within the fuel's reach."""
    geometry = Geometry.from_mission(m)
    places = [(join(join("vehicles", i), "home"), v.home) for i, v in enumerate(m.vehicles)]
    places += [(join(join("targets", i), "position"), t.position) for i, t in enumerate(m.targets)]
    for path, p in places:
        if not geometry.is_free(p):
            r.guard(lambda: r.fail(path, f"expected a point in free space: {_why_not_free(m, p)}"), None)
    if r.failed:
        return
    ref_path, ref = places[0]
    for path, p in places[1:]:
        if not geometry.reachable(ref, p):
            why = "without crossing a no-fly zone or its margin"
            r.guard(lambda: r.fail(path, f"point {list(p)} cannot be reached from {ref_path} {list(ref)} {why}",
                                   UnreachableError), None)
    if not r.failed:
        check_fuel(r, m, geometry)



def check_fuel(r: Reader, m: Mission, geometry: Geometry) -> None:
    """With fuel constraints on, every vehicle can fly to at least one target and back on its usable fuel."""
    if m.fuel.burn_per_m <= 0:
        return
    usable = m.fuel.capacity - m.fuel.f_min
    for i, v in enumerate(m.vehicles):
        nearest = min(m.targets, key=lambda t: geometry.distance(v.home, t.position))
        round_trip = geometry.distance(v.home, nearest.position) + geometry.distance(nearest.position, v.home)
        if round_trip * m.fuel.burn_per_m > usable:
            r.guard(lambda: r.fail("fuel.capacity", f"expected fuel for at least one visit: vehicles[{i}] (id {v.id}) "
                                   f"needs {round_trip * m.fuel.burn_per_m:.4g} units to reach its nearest target "
                                   f"{nearest.id!r} ({round_trip:.0f} m there and back) but has "
                                   f"{usable:.4g} above the reserve"), None)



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
