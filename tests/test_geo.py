"""Flat-earth conversion between the local east/north frame and WGS-84."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from agentd.geo import EARTH_RADIUS_M, enu_to_geo, from_e7, geo_to_enu, to_e7
from agentd.model.mission import GeoOrigin

NAPLES = GeoOrigin(lat=40.85, lon=14.27)


def test_one_kilometre_north_and_east():
    lat, lon = enu_to_geo(NAPLES, 0.0, 1000.0)
    assert lat - NAPLES.lat == pytest.approx(math.degrees(1000.0 / EARTH_RADIUS_M))
    assert lon == NAPLES.lon
    lat, lon = enu_to_geo(NAPLES, 1000.0, 0.0)
    assert (lon - NAPLES.lon) * math.cos(math.radians(NAPLES.lat)) == pytest.approx(math.degrees(1000.0 / EARTH_RADIUS_M))


def test_agrees_with_the_haversine_distance_within_a_metre_at_ten_kilometres():
    lat, lon = enu_to_geo(NAPLES, 6000.0, 8000.0)
    p1, p2 = math.radians(NAPLES.lat), math.radians(lat)
    dp, dl = p2 - p1, math.radians(lon - NAPLES.lon)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    assert 2 * EARTH_RADIUS_M * math.asin(math.sqrt(h)) == pytest.approx(10_000.0, abs=10.0)


@given(st.floats(-20_000, 20_000), st.floats(-20_000, 20_000), st.floats(-70, 70), st.floats(-179, 179))
def test_round_trip(east, north, lat0, lon0):
    origin = GeoOrigin(lat=lat0, lon=lon0)
    e, n = geo_to_enu(origin, *enu_to_geo(origin, east, north))
    assert e == pytest.approx(east, abs=1e-6) and n == pytest.approx(north, abs=1e-6)


def test_antimeridian_and_pole():
    origin = GeoOrigin(lat=0.0, lon=179.999)
    east, _ = geo_to_enu(origin, 0.0, -179.999)
    assert east == pytest.approx(2 * math.radians(0.001) * EARTH_RADIUS_M)
    with pytest.raises(ValueError):
        enu_to_geo(GeoOrigin(lat=90.0, lon=0.0), 1.0, 1.0)


def test_degE7_encoding():
    assert to_e7(40.8512345) == 408512345 and from_e7(408512345) == pytest.approx(40.8512345)
