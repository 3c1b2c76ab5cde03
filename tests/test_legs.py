"""Batch legs (agentd.model.legs) against the one-at-a-time geometry: the very same numbers, paths and memo."""

from __future__ import annotations

import random
from dataclasses import replace
from pathlib import Path

import pytest

from agentd.errors import UnreachableError
from agentd.model import geometry as geometry_module
from agentd.model.geometry import Geometry
from agentd.model.mission import Mission, NoFlyZone, Threat, Vehicle
from agentd.model.problem import Problem
from agentd.model.template import load_mission

MISSIONS = Path(__file__).resolve().parents[1] / "deploy" / "missions"


def one_at_a_time(mission: Mission) -> tuple[Geometry, dict[str, object]]:
    """Every table of ``Problem`` computed the way it was before the batch: one leg per call."""
    g = Geometry.from_mission(mission)
    pos = [t.position for t in mission.targets]
    n = len(pos)
    legs = {(a, b): (g.path(pos[a], pos[b]), g.distance(pos[a], pos[b])) for a in range(n) for b in range(a + 1, n)}
    exposure = {k: g.exposure(path) if mission.threats else 0.0 for k, (path, _) in legs.items()}
    homes = {v.id: [g.distance(p, v.home) for p in pos] for v in mission.vehicles}
    return g, {"legs": legs, "exposure": exposure, "homes": homes}


def assert_same_problem(mission: Mission) -> None:
    old_geo, old = one_at_a_time(mission)
    geo = Geometry.from_mission(mission)
    p = Problem(mission, geo)
    for (a, b), (path, d) in old["legs"].items():  # type: ignore[union-attr]
        assert p.leg_m[a][b] == p.leg_m[b][a] == d
        assert p.leg_exposure[a][b] == old["exposure"][(a, b)]  # type: ignore[index]
        assert geo.path(p.positions[a], p.positions[b]) == path  # served from the memo the batch filled
    assert p.home_m == old["homes"]
    assert list(geo._legs.items()) == list(old_geo._legs.items())  # same memo, same insertion order


def random_mission(seed: int, n_targets: int) -> Mission:
    """A random field with 1-4 rectangular zones, a margin, a threat or two, targets in free space."""
    rng = random.Random(seed)
    base = load_mission(MISSIONS / "example.yaml")
    zones = []
    for i in range(rng.randint(1, 4)):
        x, y, w, h = rng.uniform(80, 450), rng.uniform(80, 450), rng.uniform(20, 120), rng.uniform(20, 120)
        zones.append(NoFlyZone(id=f"z{i}", polygon=((x, y), (x + w, y), (x + w, y + h), (x, y + h))))
    threats = []
    for i in range(rng.randint(1, 2)):
        x, y = rng.uniform(0, 400), rng.uniform(0, 400)
        threats.append(Threat(id=f"x{i}", polygon=((x, y), (x + 200, y), (x + 150, y + 180)),
                              penalty=rng.choice([0.0, 0.002, 0.01])))
    margin = rng.choice([0.0, 10.0, 15.0])
    geo = Geometry(roi=base.roi, no_fly_zones=zones, margin_m=margin)
    targets = []
    while len(targets) < n_targets:
        p = (round(rng.uniform(0, 600), 1), round(rng.uniform(0, 600), 1))
        if geo.is_free(p) and geo.reachable(p, (30.0, 30.0)):
            targets.append(replace(base.targets[len(targets) % len(base.targets)], id=f"t{len(targets)}", position=p))
    vehicles = tuple(Vehicle(id=i + 1, home=(30.0 + 10 * i, 30.0)) for i in range(3))
    return replace(base, targets=tuple(targets), no_fly_zones=tuple(zones), threats=tuple(threats),
                   nfz_margin_m=margin, vehicles=vehicles)


def test_example_mission_tables_are_unchanged() -> None:
    assert_same_problem(load_mission(MISSIONS / "example.yaml"))


@pytest.mark.parametrize("seed", range(6))
def test_random_missions_tables_are_unchanged(seed: int) -> None:
    assert_same_problem(random_mission(seed, 25))


def test_scale_mission_tables_are_unchanged_on_a_slice() -> None:
    m = load_mission(MISSIONS / "fleet16-200.yaml")
    assert_same_problem(replace(m, targets=m.targets[:45], vehicles=m.vehicles[:4]))


def test_legs_from_a_point_equal_the_single_queries() -> None:
    m = random_mission(7, 20)
    p = Problem(m, Geometry.from_mission(m))
    g = Geometry.from_mission(m)
    for point in [(33.0, 41.0), (590.0, 12.5), (300.0, 590.0)]:
        if not g.is_free(point):
            continue
        metres, steps, exposure = p.legs_from(point)
        assert metres == [g.distance(point, q) for q in p.positions]
        assert exposure == [g.exposure(g.path(point, q)) for q in p.positions]
        assert steps == [p.steps_for(d) for d in metres]


def test_legs_from_remembers_a_point_within_its_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    from agentd.model import problem as problem_module

    m = random_mission(7, 20)
    p = Problem(m, Geometry.from_mission(m))
    asked: list[int] = []
    legs = p.geometry.legs
    monkeypatch.setattr(p.geometry, "legs", lambda pairs: asked.append(len(pairs)) or legs(pairs))
    points = [q for q in [(33.0, 41.0), (590.0, 12.5), (300.0, 590.0), (120.0, 120.0)] if p.geometry.is_free(q)]
    first = [p.legs_from(q) for q in points]
    assert [p.legs_from(q) for q in points] == first and len(asked) == len(points)  # the second round: no query
    assert p.legs_from([*points[0]]) == first[0] and len(asked) == len(points)  # a list names the same point
    monkeypatch.setattr(problem_module, "_LEGS_FROM_LIMIT", 2)
    for q in points:
        p.legs_from((q[0] + 1e-3, q[1]))
    assert len(p._legs_from) <= 2  # bounded: a moving vehicle never repeats a point


def test_memo_clears_at_its_limit_exactly_as_one_query_at_a_time(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(geometry_module, "_CACHE_LIMIT", 30)
    m = random_mission(3, 12)
    g1, g2 = Geometry.from_mission(m), Geometry.from_mission(m)
    pos = [t.position for t in m.targets]
    pairs = [(a, b) for a in pos for b in pos if a != b][:70]
    pairs += pairs[:10][::-1]  # repeated and reversed pairs: memo hits and misses after a clear
    one = [g1._leg(a, b) for a, b in pairs]
    assert g2.legs(pairs) == one
    assert list(g2._legs.items()) == list(g1._legs.items())


def test_a_point_outside_free_space_is_named_and_nothing_is_computed() -> None:
    m = load_mission(MISSIONS / "example.yaml")
    g = Geometry.from_mission(m)
    inside_zone = (320.0, 300.0)
    with pytest.raises(UnreachableError, match=r"\(320\.0, 300\.0\) is not in free space"):
        g.legs([((30.0, 30.0), (500.0, 500.0)), ((30.0, 30.0), inside_zone)])
    assert len(g._legs) == 0 and g._legs.items() == []


def test_an_enclosed_point_is_unreachable_in_batch_as_one_at_a_time() -> None:
    ring = [NoFlyZone(id=f"w{i}", polygon=poly) for i, poly in enumerate([
        ((200, 200), (400, 200), (400, 220), (200, 220)), ((200, 380), (400, 380), (400, 400), (200, 400)),
        ((200, 200), (220, 200), (220, 400), (200, 400)), ((380, 200), (400, 200), (400, 400), (380, 400))])]
    g = Geometry(roi=((0, 0), (600, 0), (600, 600), (0, 600)), no_fly_zones=ring)
    with pytest.raises(UnreachableError, match="no path") as single:
        g._leg((50.0, 50.0), (300.0, 300.0))
    with pytest.raises(UnreachableError, match="no path") as batch:
        Geometry(roi=((0, 0), (600, 0), (600, 600), (0, 600)), no_fly_zones=ring).legs([((50.0, 50.0), (300.0, 300.0))])
    assert str(batch.value) == str(single.value)
