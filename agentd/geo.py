"""Local east/north metres <-> WGS-84 latitude/longitude around a mission origin.

A flat-earth (equirectangular) approximation: one metre north is a constant
angle of latitude, one metre east a constant angle of longitude scaled by the
cosine of the origin's latitude. Over the few kilometres of a surveillance
area the error is far below a metre at 10 km and grows with the square of the
distance, which is why the origin must be near the area (the mission template
anchors it there). Pure functions with no dependency beyond the standard
library: the daemon's autopilot adapter and the ``sitl`` vehicle both import
them from here, so the onboard package never depends on the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

#: Earth radius used by the approximation (WGS-84 equatorial radius, metres).
EARTH_RADIUS_M = 6_378_137.0

_DEG_PER_M = 180.0 / (math.pi * EARTH_RADIUS_M)


class Origin(Protocol):
    """Anything with a latitude and longitude in degrees (e.g. ``GeoOrigin``)."""

    @property
    def lat(self) -> float: ...

    @property
    def lon(self) -> float: ...


@dataclass(frozen=True, kw_only=True)
class GeoPoint:
    """A WGS-84 position (degrees, metres AMSL); interchangeable with ``agentd.model.mission.GeoOrigin``.

    Kept apart from the model so that a ``sitl`` vehicle need not import it (numpy, shapely).
    """

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lat", "lon", "alt"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if not -90.0 <= self.lat <= 90.0:
            raise ValueError(f"lat must be in [-90, 90], got {self.lat}")
        if not -180.0 <= self.lon <= 180.0:
            raise ValueError(f"lon must be in [-180, 180], got {self.lon}")


def _cos_lat(origin: Origin) -> float:
    c = math.cos(math.radians(origin.lat))
    if c < 1e-6:
        raise ValueError(f"the flat-earth frame is undefined at a pole (origin latitude {origin.lat})")
    return c


def enu_to_geo(origin: Origin, east: float, north: float) -> tuple[float, float]:
    """Latitude and longitude (degrees) of the point ``east``, ``north`` metres from ``origin``."""
    lat = origin.lat + north * _DEG_PER_M
    lon = origin.lon + east * _DEG_PER_M / _cos_lat(origin)
    if not -180.0 <= lon < 180.0:
        lon = (lon + 180.0) % 360.0 - 180.0  # across the antimeridian
    return lat, lon


def geo_to_enu(origin: Origin, lat: float, lon: float) -> tuple[float, float]:
    """East and north metres of ``lat``, ``lon`` (degrees) from ``origin``."""
    dlon = (lon - origin.lon + 180.0) % 360.0 - 180.0  # shortest way round the antimeridian
    north = (lat - origin.lat) / _DEG_PER_M
    east = dlon * _cos_lat(origin) / _DEG_PER_M
    return east, north


def to_e7(degrees: float) -> int:
    """Degrees to the int32 ``degE7`` encoding of MAVLink ``*_INT`` messages."""
    return int(round(degrees * 1e7))


def from_e7(value: int) -> float:
    """``degE7`` integer back to degrees."""
    return value / 1e7
