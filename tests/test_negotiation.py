"""DSA negotiation: collision rule, commitment filter, state machine, commit round."""

from __future__ import annotations

import random

import pytest

from agentd.errors import PlanningError
from agentd.model.problem import Problem
from agentd.planning.conflicts import check_strategic_collisions, commitment_filter
from agentd.negotiation.dsa import Done, Negotiator, Plan, Send, State
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd.planning.micro import best_plan


def it(vehicle: int, *visits: tuple[int, int], committed: bool = False) -> Itinerary:
    return Itinerary(vehicle=vehicle, visits=tuple(Visit(target=k, arrive=d - 1, done=d) for k, d in visits),
                     committed=committed)


def test_earlier_arrival_keeps_the_contested_target() -> None:
    mine = it(1, (0, 10), (1, 20))
    other = it(2, (1, 15), (2, 30))
    collision, free, lost = check_strategic_collisions(mine, [other], range(4))
    assert collision and lost == {1}
    assert free == {0, 3}  # target 2 is only the peer's, target 1 the peer reaches first


def test_committed_visit_beats_an_earlier_uncommitted_one() -> None:
    mine = it(1, (0, 5))
    other = it(2, (0, 9), committed=True)
    collision, _, lost = check_strategic_collisions(mine, [other], range(2))
    assert collision and lost == {0}


def test_ties_go_to_the_lower_vehicle_id() -> None:
    a, b = it(1, (0, 10)), it(2, (0, 10))
    assert not check_strategic_collisions(a, [b], range(1))[0]
    assert check_strategic_collisions(b, [a], range(1))[0]


def test_commitment_filter_keeps_the_committed_head_and_drops_the_past(paper_problem: Problem) -> None:
    sit = VehicleSituation(vehicle=1, position=(20.0, 20.0), fuel=100.0, committed=Visit(target=4, arrive=8, done=9))
    prev = it(1, (4, 9), (5, 20), (6, 30), committed=True)
    out = commitment_filter(paper_problem, sit, 3, prev, [0] * paper_problem.n)
    assert out.committed and out.visits[0].target == 4
    assert [v.target for v in out.visits[1:]] == [5, 6][: len(out.visits) - 1]


def run_epoch(problem: Problem, negotiators: dict[int, Negotiator], situations, drop=frozenset()):
    """Drive negotiators synchronously; ``drop`` holds (round, src, dst) messages to lose."""
    actions = {vid: n.begin(epoch=0, now=0, situation=situations[vid], previous=None, last_obs=[0] * problem.n)
               for vid, n in negotiators.items()}
    out = {}
    while len(out) < len(negotiators):
        sent = {vid: a.proposal for vid, a in actions.items() if isinstance(a, Send)}
        for vid, n in negotiators.items():
            if vid in out:
                continue
            inbox = [p for src, p in sent.items() if src != vid and (p.round, src, vid) not in drop]
            a = n.on_proposals(inbox, alive=frozenset(negotiators))
            while isinstance(a, Plan):
                a = n.on_plan(best_plan(problem, a.request))
            if isinstance(a, Done):
                out[vid] = a.outcome
            actions[vid] = a
    return out


def make(problem: Problem, seed: int = 1) -> tuple[dict[int, Negotiator], dict[int, VehicleSituation]]:
    negs = {v: Negotiator(problem, v, rng=random.Random(seed * 10 + v)) for v in sorted(problem.homes)}
    sits = {v: VehicleSituation(vehicle=v, position=problem.homes[v], fuel=100.0) for v in negs}
    return negs, sits


def test_an_epoch_ends_with_disjoint_committed_itineraries(paper_problem: Problem) -> None:
    negs, sits = make(paper_problem)
    out = run_epoch(paper_problem, negs, sits)
    heads = [o.itinerary.committed_target for o in out.values() if o.itinerary.committed]
    assert len(set(heads)) == len(heads)
    # From a cold start at one common point each round settles one more vehicle
    # (ties go to the lower id), so after N_neg = 3 rounds three of the four hold
    # disjoint plans and the fourth loses everything in the commit round: it holds
    # and plans again at the next epoch.
    assert len(heads) == 3 and not out[4].itinerary.visits
    all_targets = [v.target for o in out.values() for v in o.itinerary.visits]
    assert len(all_targets) == len(set(all_targets))
    assert all(o.complete for o in out.values())
    assert all(n.state is State.IDLE for n in negs.values())


def test_missing_final_proposal_means_hold_not_commit(paper_problem: Problem) -> None:
    negs, sits = make(paper_problem)
    final_round = negs[1].n_neg + 1
    out = run_epoch(paper_problem, negs, sits, drop=frozenset({(final_round, 2, 1)}))
    assert not out[1].complete and out[1].itinerary.visits == ()
    assert out[2].complete and out[2].itinerary.committed


def test_same_seed_same_outcome(paper_problem: Problem) -> None:
    a = run_epoch(paper_problem, *make(paper_problem, seed=7))
    b = run_epoch(paper_problem, *make(paper_problem, seed=7))
    assert {v: o.itinerary for v, o in a.items()} == {v: o.itinerary for v, o in b.items()}


def test_illegal_events_name_the_state(paper_problem: Problem) -> None:
    n = Negotiator(paper_problem, 1, rng=random.Random(0))
    with pytest.raises(PlanningError, match="'proposals' is illegal in state 'idle'"):
        n.on_proposals([])
    with pytest.raises(PlanningError, match="'planned' is illegal"):
        n.on_plan(Itinerary(vehicle=1))


def test_bad_parameters_are_rejected(paper_problem: Problem) -> None:
    with pytest.raises(PlanningError, match="p must be in"):
        Negotiator(paper_problem, 1, rng=random.Random(0), p=1.5)
    with pytest.raises(PlanningError, match="n_neg"):
        Negotiator(paper_problem, 1, rng=random.Random(0), n_neg=0)
