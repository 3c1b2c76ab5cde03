"""The point-mass vehicle model shared by the MAVLink SITL and the batch simulator.

A vehicle flies at constant altitude and constant cruise speed along straight
legs between waypoints (section 2.2's point-mass assumption). Nothing here does
I/O or reads a clock: callers pass the time step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Point = tuple[float, float]


def distance(a: Point, b: Point) -> float:
    """Euclidean distance in metres."""
    return math.hypot(b[0] - a[0], b[1] - a[1])


def advance(position: Point, waypoint: Point, max_distance: float) -> tuple[Point, float, bool]:
    """Move from ``position`` towards ``waypoint`` by at most ``max_distance`` metres.

    Returns the new position, the distance actually flown and whether the
    waypoint was reached. A vehicle that reaches its waypoint stops there: the
    rest of the step is not carried over to the next leg (it will observe or
    loiter at the waypoint first).
    """
    if max_distance < 0 or not math.isfinite(max_distance):
        raise ValueError(f"max_distance must be finite and >= 0, got {max_distance}")
    remaining = distance(position, waypoint)
    if remaining <= max_distance + 1e-9:
        return waypoint, remaining, True
    f = max_distance / remaining
    new = (position[0] + f * (waypoint[0] - position[0]), position[1] + f * (waypoint[1] - position[1]))
    return new, max_distance, False


@dataclass
class PointMass:
    """Mutable kinematic state of one vehicle: position, fuel and the fuel burn model."""

    position: Point
    speed: float
    fuel: float = 100.0
    burn_per_m: float = 0.0

    def __post_init__(self) -> None:
        if not (self.speed > 0 and math.isfinite(self.speed)):
            raise ValueError(f"speed must be > 0, got {self.speed}")

    def fly_towards(self, waypoint: Point, dt: float) -> bool:
        """Fly ``dt`` seconds towards ``waypoint``; True when it is reached."""
        if dt < 0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        self.position, moved, reached = advance(self.position, waypoint, self.speed * dt)
        self.fuel = max(0.0, self.fuel - moved * self.burn_per_m)
        return reached

    def heading_deg(self, waypoint: Point) -> float:
        """Compass heading (0 = north, clockwise) from here to ``waypoint``."""
        de, dn = waypoint[0] - self.position[0], waypoint[1] - self.position[1]
        return math.degrees(math.atan2(de, dn)) % 360.0
