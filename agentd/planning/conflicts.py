"""Strategic collisions between itineraries, and the commitment filter (section 5.2).

Planning-layer rules shared by the DSA negotiator and the centralized baseline
(the negotiation layer imports planning, never the other way round).

The rule of Figure 5-1: when two proposals contain the same target, the
vehicle that completes its observation first keeps it. Refinements that make
the rule total and safe, documented in docs/MODEL.md:
- a *committed* visit (the target a vehicle is flying to or observing) beats
  any uncommitted one;
- equal times are broken by the lower vehicle id;
- a target that only a peer proposes is that peer's: it leaves my
  conflict-free set (I cannot know whether I would reach it sooner).
"""

from __future__ import annotations

from typing import Iterable, Mapping, Sequence

from agentd.model.problem import Problem
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit, visit


def _claims(it: Itinerary) -> dict[int, tuple[int, int, int]]:
    """Each target of ``it`` with its claim key ``(committed? 0 : 1, done, vehicle)``: the lower key keeps it."""
    claims: dict[int, tuple[int, int, int]] = {}
    committed, vehicle = 0 if it.committed else 1, it.vehicle
    for v in it.visits:  # only the first visit can be the committed one
        claims[v.target] = (committed, v.done, vehicle)
        committed = 1
    return claims


def check_strategic_collisions(
    mine: Itinerary, peers: Iterable[Itinerary], all_targets: Iterable[int]
) -> tuple[bool, frozenset[int], frozenset[int]]:
    """Return ``(collision, conflict_free, lost)`` for my proposal against the peers'.

    ``collision`` is set when I lose at least one target of my proposal;
    ``lost`` holds those targets; ``conflict_free`` is the set I may plan over.
    Called every round by every vehicle (and twice per vehicle per centralized
    epoch), so the claim keys are built in one loop per itinerary; pass
    ``all_targets`` as a frozenset (``Problem.all_targets``) to save a copy.
    """
    my_claims = _claims(mine)
    excluded: set[int] = set()
    lost: set[int] = set()
    me = mine.vehicle
    for other in peers:
        vehicle = other.vehicle
        if vehicle == me:
            continue
        committed = 0 if other.committed else 1
        for v in other.visits:
            k = v.target
            mine_key = my_claims.get(k)
            if mine_key is None:
                excluded.add(k)
            elif (committed, v.done, vehicle) < mine_key:
                lost.add(k)
                excluded.add(k)
            committed = 1
    conflict_free = frozenset(all_targets).difference(excluded)  # a set operation: called every round, per vehicle
    return bool(lost), conflict_free, frozenset(lost)


def retime(
    problem: Problem, situation: VehicleSituation, now: int, targets: Sequence[int], last_obs: Sequence[int]
) -> Itinerary:
    """Rebuild an itinerary for ``targets`` from the vehicle's present situation.

    Used by the commitment filter: the committed visit stays as it is, the rest
    of the previous outcome is re-timed from it, visits that no longer fit in
    the window are dropped, and utility and exposure are recomputed.
    """
    window_end = now + problem.t_w
    visits: list[Visit] = []
    if situation.committed is not None:
        visits.append(situation.committed)
        time, at = situation.committed.done, situation.committed.target
        first_steps, first_m, first_x = problem.leg_steps[at], problem.leg_m[at], problem.leg_exposure[at]
    else:
        time = now
        at = situation.at_target if situation.at_target is not None else -1
        if at >= 0:
            first_steps, first_m, first_x = problem.leg_steps[at], problem.leg_m[at], problem.leg_exposure[at]
        else:
            first_m, first_steps, first_x = problem.legs_from(situation.position)
    steps_row, m_row, x_row = first_steps, first_m, first_x
    start = time
    utility = exposure = metres = 0.0
    seen = {v.target for v in visits}
    for k in targets:
        if k in seen or k == at:
            continue
        arrive = time + steps_row[k]
        done = arrive + problem.t_obs
        if done > window_end:
            break
        utility += problem.utility.gain(k, last_obs[k], done, window_end)
        exposure += x_row[k]
        metres += m_row[k]
        visits.append(visit(k, arrive, done))
        seen.add(k)
        time, at = done, k
        steps_row, m_row, x_row = problem.leg_steps[k], problem.leg_m[k], problem.leg_exposure[k]
    return Itinerary(vehicle=situation.vehicle, visits=tuple(visits), committed=situation.committed is not None,
                     utility=utility, exposure=exposure, flight_m=metres, span=time - start)


def commitment_filter(
    problem: Problem, situation: VehicleSituation, now: int, previous: Itinerary | None, last_obs: Sequence[int]
) -> Itinerary:
    """The initial proposal of an epoch: last outcome, committed part blocked, rest re-timed."""
    tail: list[int] = []
    if previous is not None:
        done_or_committed = {situation.committed.target} if situation.committed else set()
        tail = [v.target for v in previous.visits if v.target not in done_or_committed and v.done > now]
    return retime(problem, situation, now, tail, last_obs)


def resolve(mine: Itinerary, peers: Mapping[int, Itinerary]) -> Itinerary:
    """Drop from my itinerary every target a peer keeps (the final, plan-free resolution)."""
    _, _, lost = check_strategic_collisions(mine, peers.values(), ())
    return mine.without(lost)
