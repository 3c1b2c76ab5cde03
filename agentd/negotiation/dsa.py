"""The customized Distributed Stochastic Algorithm of Figure 5-1, as a sans-IO state machine.

Theory of operation. One ``Negotiator`` per vehicle runs one negotiation per
decision epoch. It never sends, receives, plans or sleeps itself: each call
returns the next *action* for its driver (the daemon, or the batch simulator):

- ``Send(proposal)``: publish this proposal to the peers, then call
  ``on_proposals`` with whatever peers' proposals of that round arrived in time;
- ``Plan(request)``: run the micro-level planner on ``request`` (cut it
  whenever you like) and call ``on_plan`` with the best itinerary found;
- ``Done(outcome)``: the epoch's agreed itinerary.

Rounds 1..N_neg are Figure 5-1's loop: send, receive, check strategic
collisions, replan on a collision or with probability ``p``. Round N_neg + 1 is
our *commit round*: the final proposals are exchanged once more and lost
targets dropped without replanning, so every vehicle decides with the same
information. A vehicle takes a *new* commitment only when it heard the final
proposal of every peer it believes alive; otherwise it holds this epoch. That
rule is what keeps two vehicles from ever committing to the same target when
messages are lost (tests/test_negotiation_properties.py). A missing proposal
is replaced by that peer's last known one.
"""

from __future__ import annotations

import enum
import random
from typing import Iterable, Mapping, Sequence

from agentd.errors import PlanningError
from agentd.model.problem import Problem
from agentd.negotiation.base import Action, Done, Outcome, Plan, Proposal, Send
from agentd.planning.conflicts import check_strategic_collisions, commitment_filter, resolve
from agentd.planning.itinerary import Itinerary, VehicleSituation
from agentd.planning.micro import PlanRequest


class State(enum.Enum):
    IDLE = "idle"
    AWAIT_PROPOSALS = "await_proposals"
    AWAIT_PLAN = "await_plan"
    AWAIT_FINALS = "await_finals"


class Event(enum.Enum):
    BEGIN = "begin"
    PROPOSALS = "proposals"
    PLANNED = "planned"


# Every legal transition, at a glance: (state, event) -> state after it.
# AWAIT_PROPOSALS + PROPOSALS goes to AWAIT_PLAN, to AWAIT_PROPOSALS (next
# round, no replanning), or to AWAIT_FINALS (after the last round).
TRANSITIONS: dict[tuple[State, Event], tuple[State, ...]] = {
    (State.IDLE, Event.BEGIN): (State.AWAIT_PROPOSALS,),
    (State.AWAIT_PROPOSALS, Event.PROPOSALS): (State.AWAIT_PLAN, State.AWAIT_PROPOSALS, State.AWAIT_FINALS),
    (State.AWAIT_PLAN, Event.PLANNED): (State.AWAIT_PROPOSALS, State.AWAIT_FINALS),
    (State.AWAIT_FINALS, Event.PROPOSALS): (State.IDLE,),
    # A driver may abandon an epoch at any point (deadline, new mission): begin again.
    (State.AWAIT_PROPOSALS, Event.BEGIN): (State.AWAIT_PROPOSALS,),
    (State.AWAIT_PLAN, Event.BEGIN): (State.AWAIT_PROPOSALS,),
    (State.AWAIT_FINALS, Event.BEGIN): (State.AWAIT_PROPOSALS,),
}


class DsaNegotiator:
    """One vehicle's side of the DSA negotiation (pure: a seeded RNG, no I/O, no clock)."""

    kind = "dsa"

    def __init__(self, problem: Problem, vehicle: int, *, rng: random.Random,
                 p: float | None = None, n_neg: int | None = None, max_expansions: int = 48) -> None:
        self.problem = problem
        self.vehicle = vehicle
        self.rng = rng
        self.p = problem.mission.dsa.p if p is None else p
        self.n_neg = problem.mission.dsa.n_neg if n_neg is None else n_neg
        if not 0.0 <= self.p <= 1.0:
            raise PlanningError(f"DSA p must be in [0, 1], got {self.p}")
        if self.n_neg < 1:
            raise PlanningError(f"DSA n_neg must be >= 1, got {self.n_neg}")
        self.max_expansions = max_expansions
        self.exchanges = self.n_neg + 1
        self.state = State.IDLE
        self.known: dict[int, Itinerary] = {}  # last proposal heard from each peer
        self._stamps: dict[int, tuple[int, int]] = {}  # (epoch, round) of each known proposal
        self._epoch = -1
        self._round = 0
        self._now = 0
        self._situation: VehicleSituation | None = None
        self._last_obs: Sequence[int] = ()
        self._mine = Itinerary(vehicle=vehicle)
        self._must_plan = False
        self._replans = 0
        self._collisions = 0

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def round(self) -> int:
        return self._round

    def _move(self, event: Event, to: State) -> None:
        allowed = TRANSITIONS.get((self.state, event))
        if allowed is None or to not in allowed:
            raise PlanningError(f"negotiator of vehicle {self.vehicle}: event {event.value!r} is illegal in state {self.state.value!r}")
        self.state = to

    def begin(self, *, epoch: int, now: int, situation: VehicleSituation, previous: Itinerary | None,
              last_obs: Sequence[int], alive: frozenset[int] | None = None,
              peers: Mapping[int, VehicleSituation] | None = None,
              members: frozenset[int] | None = None) -> Action:
        """Start the negotiation of ``epoch`` at step ``now``; returns the round-1 Send (``peers``, ``members`` unused)."""
        if situation.vehicle != self.vehicle:
            raise PlanningError(f"situation of vehicle {situation.vehicle} given to negotiator {self.vehicle}")
        self._move(Event.BEGIN, State.AWAIT_PROPOSALS)
        self._epoch, self._round, self._now = epoch, 1, now
        self._situation, self._last_obs = situation, last_obs
        self._mine = commitment_filter(self.problem, situation, now, previous, last_obs)
        negotiable = self._mine.visits[1:] if self._mine.committed else self._mine.visits
        self._must_plan = not negotiable
        self._replans = self._collisions = 0
        return Send(self._proposal())

    def _proposal(self) -> Proposal:
        return Proposal(vehicle=self.vehicle, epoch=self._epoch, round=self._round, itinerary=self._mine)

    def _peers(self, received: Iterable[Proposal]) -> tuple[dict[int, Itinerary], set[int]]:
        """This round's peer itineraries and who was heard this round.

        Every proposal heard (even a late one of an earlier round) refreshes that
        peer's last known proposal; a peer not heard this round is planned
        around with its last known one, minus the visits already past.
        """
        heard: set[int] = set()
        for prop in received:
            if prop.vehicle == self.vehicle:
                continue
            if prop.epoch == self._epoch and prop.round == self._round:
                heard.add(prop.vehicle)
            stamp = (prop.epoch, prop.round)
            if stamp >= self._stamps.get(prop.vehicle, (-1, -1)):
                self._stamps[prop.vehicle] = stamp
                self.known[prop.vehicle] = prop.itinerary
        out: dict[int, Itinerary] = {}
        for vid, it in self.known.items():
            if vid in heard:
                out[vid] = it
            else:
                live = tuple(v for v in it.visits if v.done > self._now)
                keep_commit = it.committed and bool(live) and live[0] == it.visits[0]
                out[vid] = Itinerary(vehicle=vid, visits=live, committed=keep_commit)
        return out, heard

    def on_proposals(self, received: Iterable[Proposal], *, alive: frozenset[int] | None = None) -> Action:
        """Feed the peers' proposals that arrived for the current round (any order, any staleness)."""
        if self.state not in (State.AWAIT_PROPOSALS, State.AWAIT_FINALS):
            raise PlanningError(f"negotiator of vehicle {self.vehicle}: event 'proposals' is illegal in state {self.state.value!r}")
        peers, heard = self._peers(received)
        if self.state is State.AWAIT_FINALS:
            self._move(Event.PROPOSALS, State.IDLE)
            final = resolve(self._mine, peers)
            expected = (alive if alive is not None else frozenset(self.known)) - {self.vehicle}
            complete = expected <= heard
            if not final.committed and final.visits and not complete:
                final = Itinerary(vehicle=self.vehicle)  # hold: not safe to take a new commitment
            elif not final.committed and final.visits:
                final = Itinerary(vehicle=self.vehicle, visits=final.visits, committed=True, utility=final.utility,
                                  exposure=final.exposure, flight_m=final.flight_m)
            return Done(Outcome(itinerary=final, complete=complete, replans=self._replans, collisions=self._collisions))
        collision, conflict_free, _ = check_strategic_collisions(self._mine, peers.values(), self.problem.all_targets)
        self._collisions += int(collision)
        r = self.rng.random()
        if collision or r < self.p or self._must_plan:
            self._move(Event.PROPOSALS, State.AWAIT_PLAN)
            assert self._situation is not None
            return Plan(PlanRequest(now=self._now, situation=self._situation, candidates=conflict_free,
                                    last_obs=self._last_obs, max_expansions=self.max_expansions))
        return self._next_round(Event.PROPOSALS)

    def on_plan(self, itinerary: Itinerary) -> Action:
        """Feed the planner's result for the last ``Plan`` request."""
        if itinerary.vehicle != self.vehicle:
            raise PlanningError(f"plan for vehicle {itinerary.vehicle} given to negotiator {self.vehicle}")
        if self.state is not State.AWAIT_PLAN:
            raise PlanningError(f"negotiator of vehicle {self.vehicle}: event 'planned' is illegal in state {self.state.value!r}")
        self._mine = itinerary
        self._must_plan = False
        self._replans += 1
        return self._next_round(Event.PLANNED)

    def _next_round(self, event: Event) -> Action:
        if self._round < self.n_neg:
            self._move(event, State.AWAIT_PROPOSALS)
        else:
            self._move(event, State.AWAIT_FINALS)
        self._round += 1
        return Send(self._proposal())


Negotiator = DsaNegotiator  # the name every caller used before the seam had two implementations
__all__ = ["Action", "Done", "DsaNegotiator", "Negotiator", "Outcome", "Plan", "Proposal", "Send"]
