"""Geometry: free space, shortest paths against hand-computed lengths, exposure, degenerate cases."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agentd.model.geometry as geometry_module
from agentd.errors import UnreachableError
from agentd.model import Geometry, NoFlyZone, Threat, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "deploy" / "missions"
R2 = math.sqrt(2)


def square(x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[float, float], ...]:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def nfz(zid: str, *corners: float) -> NoFlyZone:
    return NoFlyZone(id=zid, polygon=square(*corners))


def length(path: tuple[tuple[float, float], ...]) -> float:
    return sum(math.dist(p, q) for p, q in zip(path, path[1:]))


FIELD = square(0, 0, 100, 100)


# -- fast path ------------------------------------------------------------------------


def test_fast_path_is_hypot_and_never_calls_shapely(monkeypatch: pytest.MonkeyPatch) -> None:
    g = Geometry(roi=FIELD)

    class Boom:
        def __getattr__(self, name: str) -> object:
            raise AssertionError(f"fast path touched shapely.{name}")

        def __call__(self, *args: object, **kwargs: object) -> object:
            raise AssertionError("fast path built a shapely geometry")

    for name in ("shapely", "LineString", "ShapelyPoint", "ShapelyPolygon"):
        monkeypatch.setattr(geometry_module, name, Boom())
    assert g.distance((0, 0), (30, 40)) == 50.0
    assert g.path((0, 0), (30, 40)) == ((0.0, 0.0), (30.0, 40.0))
    d = g.distance_matrix([(0, 0), (3, 4), (6, 8)])
    assert np.allclose(d, [[0, 5, 10], [5, 0, 5], [10, 5, 0]])


def test_non_convex_roi_leaves_the_fast_path_and_bends_at_the_reflex_corner() -> None:
    ell = ((0, 0), (100, 0), (100, 40), (40, 40), (40, 100), (0, 100))
    g = Geometry(roi=ell)
    assert g.path((80, 20), (20, 80)) == ((80.0, 20.0), (40.0, 40.0), (20.0, 80.0))
    assert g.distance((80, 20), (20, 80)) == pytest.approx(2 * math.hypot(40, 20))


# -- paths around no-fly zones ---------------------------------------------------------


def test_path_around_one_square_without_margin() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)])
    path = g.path((20, 50), (80, 50))
    assert path[0] == (20.0, 50.0) and path[-1] == (80.0, 50.0)
    assert path[1:3] in (((40.0, 40.0), (60.0, 40.0)), ((40.0, 60.0), (60.0, 60.0)))
    assert g.distance((20, 50), (80, 50)) == pytest.approx(2 * math.hypot(20, 10) + 20)
    assert not g.violates(path)


def test_margin_grows_the_zone_with_square_corners() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)], margin_m=5)
    assert g.distance((20, 50), (80, 50)) == pytest.approx(2 * 15 * R2 + 30)
    assert not g.is_free((36, 50)) and g.is_free((34, 50))


def test_path_weaves_over_one_zone_and_under_the_next() -> None:
    roi = square(0, 0, 200, 100)
    zones = [nfz("low", 40, 0, 60, 70), nfz("high", 120, 30, 140, 100)]  # each touches the ROI edge
    g = Geometry(roi=roi, no_fly_zones=zones)
    path = g.path((20, 50), (180, 50))
    assert path == ((20.0, 50.0), (40.0, 70.0), (60.0, 70.0), (120.0, 30.0), (140.0, 30.0), (180.0, 50.0))
    expected = math.hypot(20, 20) + 20 + math.hypot(60, 40) + 20 + math.hypot(40, 20)
    assert g.distance((20, 50), (180, 50)) == pytest.approx(expected)
    assert g.distance((180, 50), (20, 50)) == pytest.approx(expected)
    assert g.path((180, 50), (20, 50)) == path[::-1]


def test_touching_zones_merge_and_leave_no_gap_between_them() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("a", 40, 20, 50, 80), nfz("b", 50, 20, 60, 80)])
    assert not g.segment_free((50, 0), (50, 100))  # the shared edge is inside the merged zone
    assert not g.is_free((50, 50))
    assert g.distance((20, 50), (80, 50)) == pytest.approx(2 * math.hypot(20, 30) + 20)


def test_overlapping_zones_are_one_obstacle() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("a", 40, 40, 55, 60), nfz("b", 45, 40, 60, 60)])
    assert g.distance((20, 50), (80, 50)) == pytest.approx(2 * math.hypot(20, 10) + 20)


def test_roi_hole_is_an_obstacle_like_a_zone() -> None:
    g = Geometry(roi=FIELD, roi_holes=[square(40, 40, 60, 60)])
    assert not g.is_free((50, 50)) and g.is_free((40, 50))
    assert g.distance((20, 50), (80, 50)) == pytest.approx(2 * math.hypot(20, 10) + 20)


# -- degenerate points ----------------------------------------------------------------


def test_points_on_edges_are_free_and_edges_can_be_flown_along() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)])
    assert g.is_free((0, 50)) and g.is_free((40, 50)) and g.is_free((40, 40))
    assert g.segment_free((40, 30), (40, 70))  # along the zone's west edge
    assert not g.segment_free((40, 45), (60, 45))  # through it
    assert not g.is_free((-0.01, 50)) and not g.is_free((50, 50))


def test_endpoints_exactly_on_the_buffered_boundary() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)], margin_m=5)
    assert g.distance((35, 50), (65, 50)) == pytest.approx(15 + 30 + 15)
    assert g.distance((35, 35), (65, 65)) == pytest.approx(60)  # both on grown corners (graph nodes)
    assert g.distance((35 + 1e-9, 50), (65 - 1e-9, 50)) == pytest.approx(60)  # a hair inside still works
    assert g.path((35, 50), (35, 60)) == ((35.0, 50.0), (35.0, 60.0))  # straight along the boundary


def test_unreachable_target_inside_a_ring_of_zones() -> None:
    ring = [nfz("s", 30, 30, 70, 35), nfz("n", 30, 65, 70, 70), nfz("w", 30, 30, 35, 70), nfz("e", 65, 30, 70, 70)]
    g = Geometry(roi=FIELD, no_fly_zones=ring)
    assert g.is_free((50, 50)) and g.is_free((10, 10))
    assert not g.reachable((10, 10), (50, 50)) and g.reachable((10, 10), (90, 90))
    with pytest.raises(UnreachableError, match="no path"):
        g.path((10, 10), (50, 50))


def test_endpoint_outside_free_space_is_unreachable() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)], margin_m=5)
    with pytest.raises(UnreachableError, match="not in free space"):
        g.distance((10, 10), (50, 50))
    assert g.nearest_free((50, 37)) == pytest.approx((50, 35))


# -- exposure and violations ----------------------------------------------------------


def test_exposure_of_a_segment_crossing_a_threat_square() -> None:
    g = Geometry(roi=FIELD, threats=[Threat(id="h", polygon=square(40, 40, 60, 60), penalty=2.0)])
    assert g.exposure([(0, 50), (100, 50)]) == pytest.approx(2.0 * 20)
    assert g.exposure([(40, 40), (60, 60)]) == pytest.approx(2.0 * 20 * R2)
    assert g.exposure([(0, 10), (100, 10)]) == 0.0
    assert g.exposure([(0, 50), (100, 50), (0, 50)]) == pytest.approx(2 * 2.0 * 20)  # doubling back pays twice


def test_overlapping_threats_each_charge_their_own_penalty() -> None:
    g = Geometry(roi=FIELD, threats=[Threat(id="a", polygon=square(40, 40, 60, 60), penalty=1.0)])
    g2 = g.with_threat(Threat(id="b", polygon=square(50, 40, 70, 60), penalty=3.0))
    assert g2.exposure([(0, 50), (100, 50)]) == pytest.approx(20 * 1.0 + 20 * 3.0)
    assert g.exposure([(0, 50), (100, 50)]) == pytest.approx(20.0)  # the original is unchanged


def test_violates_checks_the_unbuffered_zone_and_the_roi() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)], margin_m=5)
    assert g.violates([(0, 50), (100, 50)])
    assert not g.violates([(38, 0), (38, 100)])  # inside the margin, outside the zone itself
    assert not g.violates([(40, 0), (40, 100)])  # along the zone's edge
    assert g.violates([(10, 10), (110, 10)])
    assert not g.violates(g.path((20, 50), (80, 50)))


def test_with_no_fly_zone_returns_a_new_geometry_and_keeps_the_original() -> None:
    g = Geometry(roi=FIELD)
    assert g.distance((20, 50), (80, 50)) == 60.0
    g2 = g.with_no_fly_zone(nfz("z", 40, 40, 60, 60))
    assert g2.distance((20, 50), (80, 50)) == pytest.approx(2 * math.hypot(20, 10) + 20)
    assert g.distance((20, 50), (80, 50)) == 60.0 and g.no_fly_zones == ()
    assert g.path((20, 50), (80, 50)) == ((20.0, 50.0), (80.0, 50.0))


def test_distance_matrix_matches_distance() -> None:
    g = Geometry(roi=FIELD, no_fly_zones=[nfz("z", 40, 40, 60, 60)])
    pts = [(20, 50), (80, 50), (50, 10), (50, 90)]
    d = g.distance_matrix(pts)
    assert d.shape == (4, 4) and np.allclose(d, d.T) and np.all(np.diag(d) == 0)
    for i, a in enumerate(pts):
        for j, b in enumerate(pts):
            assert d[i, j] == pytest.approx(g.distance(a, b))


def test_invalid_polygons_are_refused() -> None:
    with pytest.raises(ValueError, match="roi"):
        Geometry(roi=((0, 0), (10, 10), (10, 0), (0, 10)))
    with pytest.raises(ValueError, match="margin"):
        Geometry(roi=FIELD, margin_m=-1)


# -- the demo map, property-tested ----------------------------------------------------

EXAMPLE = Geometry.from_mission(load_mission(MISSIONS / "example.yaml"))
coord = st.floats(min_value=0, max_value=600, allow_nan=False)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.tuples(coord, coord), st.tuples(coord, coord))
def test_paths_on_the_demo_map_are_free_and_no_shorter_than_straight(a: tuple, b: tuple) -> None:
    if not (EXAMPLE.is_free(a) and EXAMPLE.is_free(b)):
        with pytest.raises(UnreachableError):
            EXAMPLE.path(a, b)
        return
    path = EXAMPLE.path(a, b)
    assert path[0] == a and path[-1] == b
    assert all(EXAMPLE.segment_free(p, q) for p, q in zip(path, path[1:]))
    assert not EXAMPLE.violates(path)
    assert EXAMPLE.distance(a, b) == pytest.approx(length(path))
    assert EXAMPLE.distance(a, b) >= math.dist(a, b) - 1e-9


def test_a_pickled_geometry_answers_the_same() -> None:
    import pickle

    clone = pickle.loads(pickle.dumps(EXAMPLE))  # the batch simulator may ship it to worker processes
    for a, b in [((30, 30), (540, 560)), ((100, 300), (500, 300))]:
        assert clone.path(a, b) == EXAMPLE.path(a, b)
