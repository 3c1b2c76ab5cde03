"""Itineraries: what a planner proposes and a vehicle flies (frozen, index-based)."""

from __future__ import annotations

from dataclasses import dataclass

from agentd.model.mission import Point, Rank


@dataclass(frozen=True, kw_only=True, slots=True)
class Visit:
    """One planned observation: arrive at ``arrive``, observation complete at ``done`` (steps)."""

    target: int
    arrive: int
    done: int

    def __post_init__(self) -> None:
        if self.done < self.arrive:
            raise ValueError(f"visit of target {self.target} completes ({self.done}) before it arrives ({self.arrive})")


_VISITS: dict[tuple[int, int, int], Visit] = {}
_VISITS_LIMIT = 1 << 16  # distinct visits remembered by ``visit`` before the memo is dropped


def visit(target: int, arrive: int, done: int) -> Visit:
    """``Visit(target=target, arrive=arrive, done=done)``, one object per distinct visit.

    A visit is frozen, so the planners share one: the same visit comes back from every
    replanning of a vehicle in an epoch and from every epoch's commitment filter until it is
    flown, and a dictionary lookup costs a fraction of a dataclass's validated ``__init__``.
    """
    key = (target, arrive, done)
    v = _VISITS.get(key)
    if v is None:
        if len(_VISITS) >= _VISITS_LIMIT:
            _VISITS.clear()
        v = _VISITS[key] = Visit(target=target, arrive=arrive, done=done)
    return v


@dataclass(frozen=True, kw_only=True)
class Itinerary:
    """A vehicle's ordered visits; ``visits[0]`` is committed when ``committed`` is set."""

    vehicle: int
    visits: tuple[Visit, ...] = ()
    committed: bool = False
    utility: float = 0.0  # eq. 12 marginal window utility of the negotiable visits
    exposure: float = 0.0  # threat penalty (sum of penalty x metres inside threats)
    flight_m: float = 0.0  # metres flown by the negotiable visits
    span: int = 0  # steps from the start of the negotiable visits to the last one's completion

    @property
    def score(self) -> float:
        """Utility less the threat penalty: what the micro planner maximizes under ``Rank.TOTAL``."""
        return self.utility - self.exposure

    def merit(self, rank: Rank) -> float:
        """How the planner and the Broker's min-ECI goal rank this itinerary (docs/MODEL.md)."""
        return self.score / (self.span + 1) if rank is Rank.RATE else self.score

    @property
    def head(self) -> Visit | None:
        return self.visits[0] if self.visits else None

    @property
    def committed_target(self) -> int | None:
        return self.visits[0].target if (self.committed and self.visits) else None

    def targets(self) -> tuple[int, ...]:
        return tuple(v.target for v in self.visits)

    def eta(self, target: int) -> int | None:
        for v in self.visits:
            if v.target == target:
                return v.done
        return None

    def without(self, lost: frozenset[int]) -> "Itinerary":
        """The same itinerary with the ``lost`` targets removed (later ETAs are kept: they only get safer)."""
        if not lost or not any(v.target in lost for v in self.visits):
            return self
        keep = tuple(v for v in self.visits if v.target not in lost)
        committed = self.committed and bool(keep) and keep[0] == self.visits[0]
        return Itinerary(
            vehicle=self.vehicle,
            visits=keep,
            committed=committed,
            utility=self.utility,
            exposure=self.exposure,
            flight_m=self.flight_m,
            span=self.span,
        )


@dataclass(frozen=True, kw_only=True)
class VehicleSituation:
    """What a vehicle's planner needs to know about itself at a decision epoch."""

    vehicle: int
    position: Point
    fuel: float
    committed: Visit | None = None  # the visit it is flying to or observing (commitment filter)
    at_target: int | None = None  # the target it is sitting on, if any (for exact leg times)
