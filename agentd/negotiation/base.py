"""The negotiation seam: what every negotiator exchanges with its driver.

A negotiator is one vehicle's side of the fleet's negotiation, pure and
sans-IO (h11-style): each call returns the next *action* for its driver (the
daemon's ``agentd.daemon.negotiation.NegotiationDriver`` or the batch
simulator's ``sitl.batch.NegotiatorStrategy``), which does the sending,
receiving and planning:

- ``Send(proposal)``: publish this proposal to the peers, then call
  ``on_proposals`` with the peers' proposals of that round that arrived in time;
- ``Plan(request)``: run the micro-level planner on ``request`` (cut it
  whenever you like) and call ``on_plan`` with the best itinerary found;
- ``Done(outcome)``: the epoch's agreed itinerary.

Two negotiators implement it (``make_negotiator`` picks one from the mission's
``negotiation.kind``): the paper's DSA (``dsa.DsaNegotiator``, N_neg rounds and
a commit round per epoch) and the patrol negotiator (``patrol.PatrolNegotiator``,
one exchange per epoch over a shared patrol plan; the default).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Protocol, Sequence

from agentd.planning.itinerary import Itinerary, VehicleSituation
from agentd.planning.micro import PlanRequest


@dataclass(frozen=True, kw_only=True)
class Proposal:
    """What goes on the wire each round: who, which epoch and round, and the itinerary."""

    vehicle: int
    epoch: int
    round: int  # 1-based exchange within the epoch (DSA: n_neg + 1 is the commit round)
    itinerary: Itinerary
    taking: bool = False  # patrol: the proposer takes its first visit as a new commitment this epoch unless beaten
    plan: int | None = None  # patrol: digest of the inputs of the proposer's plan (equal digests: equal plans)


@dataclass(frozen=True)
class Send:
    proposal: Proposal


@dataclass(frozen=True)
class Plan:
    request: PlanRequest


@dataclass(frozen=True, kw_only=True)
class Outcome:
    itinerary: Itinerary
    complete: bool  # every live peer's proposal of the last exchange was heard
    replans: int
    collisions: int
    waiting: bool = False  # no new commitment by design (early for its patrol slot), not for want of agreement


@dataclass(frozen=True)
class Done:
    outcome: Outcome


Action = Send | Plan | Done


class Negotiator(Protocol):
    """One vehicle's side of the negotiation, epoch after epoch (pure: seeded RNG, no I/O, no clock)."""

    kind: str
    vehicle: int
    exchanges: int  # proposal exchanges per epoch

    @property
    def epoch(self) -> int: ...

    @property
    def round(self) -> int: ...

    def begin(self, *, epoch: int, now: int, situation: VehicleSituation, previous: Itinerary | None,
              last_obs: Sequence[int], alive: frozenset[int] | None = None,
              peers: Mapping[int, VehicleSituation] | None = None,
              members: frozenset[int] | None = None) -> Action:
        """Start the negotiation of ``epoch`` at step ``now``; returns the round-1 Send.

        ``alive``: the peers taking part; ``peers``: what is known of their
        situations; ``members``: the peers a fleet plan is for, those in sight
        and those out of sight a moment (default ``alive``). The patrol
        negotiator plans from both; the DSA, which plans per vehicle, ignores them.
        """
        ...

    def on_proposals(self, received: Iterable[Proposal], *, alive: frozenset[int] | None = None) -> Action:
        """Feed the peers' proposals that arrived for the current round (any order, any staleness)."""
        ...

    def on_plan(self, itinerary: Itinerary) -> Action:
        """Feed the planner's result for the last ``Plan`` request."""
        ...
