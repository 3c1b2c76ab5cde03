"""The mission template as frozen, self-validating dataclasses.

This is what the operator states (``mission.yaml``) once parsed: everything is in
SI units in a local east/north frame (metres, seconds) anchored at a geodetic
origin. ``agentd.model.template`` parses and validates YAML into these objects;
``agentd.model.problem.Problem`` is the integer-step view the planning core works in.

Units, fixed once here so nothing else has to guess:
- positions: metres east/north of ``origin``;
- ``v0``: metres per second; ``step_s``: seconds per discrete step;
- ``t_obs``, ``t_w``: seconds, each an integer multiple of ``step_s``;
- ``p_e``: probability density of the event per second; ``CostModel.c``: cost
  per event (constant) or per event per second of detection delay (linear);
- fuel: ``capacity`` and ``f_min`` in fuel units, ``burn_per_m`` per metre flown;
- ``nfz_margin_m``: metres of clearance kept from every no-fly zone.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Literal

Point = tuple[float, float]
Polygon = tuple[Point, ...]


def _finite(name: str, value: float) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")


@dataclass(frozen=True, kw_only=True)
class GeoOrigin:
    """Geodetic anchor of the local east/north frame (WGS-84 degrees, metres AMSL)."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        _finite("origin.lat", self.lat)
        _finite("origin.lon", self.lon)
        _finite("origin.alt", self.alt)
        if not -90.0 <= self.lat <= 90.0:
            raise ValueError(f"origin.lat must be in [-90, 90], got {self.lat}")
        if not -180.0 <= self.lon <= 180.0:
            raise ValueError(f"origin.lon must be in [-180, 180], got {self.lon}")


@dataclass(frozen=True, kw_only=True)
class CostModel:
    """C_E(d): the cost of an event detected ``d`` seconds after it occurred."""

    kind: Literal["constant", "linear"] = "constant"
    c: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("constant", "linear"):
            raise ValueError(f"cost.kind must be 'constant' or 'linear', got {self.kind!r}")
        _finite("cost.c", self.c)
        if self.c <= 0:
            raise ValueError(f"cost.c must be > 0, got {self.c}")


@dataclass(frozen=True, kw_only=True)
class PiecewiseRate:
    """A piecewise-constant P_E(t): ``values[i]`` holds from ``starts[i]`` (seconds since mission start)."""

    starts: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.starts) != len(self.values) or not self.starts:
            raise ValueError("p_e pieces need as many starts as values, at least one")
        if self.starts[0] != 0:
            raise ValueError("the first p_e piece must start at 0")
        if any(b <= a for a, b in zip(self.starts, self.starts[1:])):
            raise ValueError("p_e piece starts must be strictly increasing")
        for v in self.values:
            _finite("p_e", v)
            if not 0 <= v:
                raise ValueError(f"p_e must be >= 0, got {v}")

    def at(self, t: float) -> float:
        """P_E at ``t`` seconds since mission start."""
        value = self.values[0]
        for start, v in zip(self.starts, self.values):
            if t >= start:
                value = v
            else:
                break
        return value


@dataclass(frozen=True, kw_only=True)
class Target:
    """A surveillance target: one representative waypoint with its event model."""

    id: str
    position: Point
    p_e: PiecewiseRate
    cost: CostModel = field(default_factory=CostModel)


@dataclass(frozen=True, kw_only=True)
class NoFlyZone:
    id: str
    polygon: Polygon


@dataclass(frozen=True, kw_only=True)
class Threat:
    """A region that may be crossed at a price: ``penalty`` per metre flown inside it."""

    id: str
    polygon: Polygon
    penalty: float = 1.0


@dataclass(frozen=True, kw_only=True)
class DsaConfig:
    p: float = 0.3
    n_neg: int = 3
    round_timeout_s: float = 0.2


class NegotiationKind(enum.Enum):
    """Which negotiator the fleet runs (docs/MODEL.md, "Negotiators")."""

    PATROL = "patrol"  # the default: a shared patrol plan, one proposal exchange per epoch
    DSA = "dsa"  # the paper's DSA (Figure 5-1): N_neg rounds and a commit round per epoch


@dataclass(frozen=True, kw_only=True)
class NegotiationConfig:
    kind: NegotiationKind = NegotiationKind.PATROL


@dataclass(frozen=True, kw_only=True)
class FuelConfig:
    """Fuel as the planner sees it; ``burn_per_m == 0`` disables fuel constraints."""

    capacity: float = 100.0
    burn_per_m: float = 0.0
    f_min: float = 0.0


class Goal(enum.Enum):
    """The active goal (section 3.3); only the operator changes it."""

    MIN_ECI = "min_eci"
    MIN_TIME = "min_time"
    MIN_THREAT = "min_threat"
    WEIGHTED = "weighted"


@dataclass(frozen=True, kw_only=True)
class GoalConfig:
    kind: Goal = Goal.MIN_ECI
    w_eci: float = 1.0
    w_time: float = 0.0
    w_threat: float = 0.0


class Rank(enum.Enum):
    """How the micro planner ranks candidate itineraries (docs/MODEL.md, "Ranking itineraries")."""

    TOTAL = "total"  # the window utility of eq. 12 less the threat penalty (the paper)
    RATE = "rate"  # that score per step the itinerary takes


@dataclass(frozen=True, kw_only=True)
class PlannerConfig:
    rank: Rank = Rank.TOTAL


@dataclass(frozen=True, kw_only=True)
class Vehicle:
    id: int
    home: Point
    # Its Ed25519 public key (32 raw bytes), when the mission binds peer messages to vehicles (docs/PROTOCOL.md,
    # "Vehicle identity"): a mission lists one for every vehicle or none, so trust in it is the mission's.
    key: bytes | None = None


@dataclass(frozen=True, kw_only=True)
class Mission:
    """A validated mission template (see ``agentd.model.template`` for parsing)."""

    name: str
    revision: int
    origin: GeoOrigin
    altitude_m: float
    roi: Polygon
    roi_holes: tuple[Polygon, ...]
    targets: tuple[Target, ...]
    no_fly_zones: tuple[NoFlyZone, ...]
    threats: tuple[Threat, ...]
    vehicles: tuple[Vehicle, ...]
    t_obs: float
    v0: float
    step_s: float
    t_w: float
    epoch_s: float
    beta: float
    dsa: DsaConfig
    fuel: FuelConfig
    goal: GoalConfig
    nfz_margin_m: float = 0.0  # metres every path keeps from every no-fly zone
    planner: PlannerConfig = PlannerConfig()
    negotiation: NegotiationConfig = NegotiationConfig()
    altitude_step_m: float = 5.0  # vertical separation between the vehicles' layers

    def altitude_of(self, vehicle_id: int) -> float:
        """The cruise altitude of ``vehicle_id``: its own layer, ``altitude_m`` + index in ``vehicles`` × step."""
        index = next((i for i, v in enumerate(self.vehicles) if v.id == vehicle_id), 0)
        return self.altitude_m + index * self.altitude_step_m

    def target(self, target_id: str) -> Target:
        for t in self.targets:
            if t.id == target_id:
                return t
        raise KeyError(target_id)

    def home(self, vehicle_id: int) -> Point:
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v.home
        raise KeyError(vehicle_id)

    def vehicle_keys(self) -> dict[int, bytes]:
        """Each vehicle's public key by id (empty when the mission lists none: peer messages go unsigned)."""
        return {v.id: v.key for v in self.vehicles if v.key is not None}

    def steps(self, seconds: float) -> int:
        """Seconds to whole steps (templates are validated to be exact multiples)."""
        return int(round(seconds / self.step_s))
