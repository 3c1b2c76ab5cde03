"""The pure model: the mission contract, its template parser and the map geometry."""

from agentd.model.geometry import Geometry
from agentd.model.mission import (
    CostModel,
    DsaConfig,
    FuelConfig,
    GeoOrigin,
    Goal,
    GoalConfig,
    Mission,
    NoFlyZone,
    PiecewiseRate,
    Point,
    Polygon,
    Target,
    Threat,
    Vehicle,
)
from agentd.model.template import load_mission, mission_to_dict, parse_mission, parse_no_fly_zone, parse_threat

__all__ = [
    "CostModel",
    "DsaConfig",
    "FuelConfig",
    "GeoOrigin",
    "Geometry",
    "Goal",
    "GoalConfig",
    "Mission",
    "NoFlyZone",
    "PiecewiseRate",
    "Point",
    "Polygon",
    "Target",
    "Threat",
    "Vehicle",
    "load_mission",
    "mission_to_dict",
    "parse_mission",
    "parse_no_fly_zone",
    "parse_threat",
]
