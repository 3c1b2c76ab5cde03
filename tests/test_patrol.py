"""The patrol planner and negotiator: structure, schedule, determinism, and no double commitment."""

from __future__ import annotations

import random
from dataclasses import replace

import numpy as np
import pytest

from agentd.errors import PlanningError
from agentd.model.mission import NegotiationKind, PiecewiseRate, Target, Vehicle
from agentd.model.problem import FreeSpace, Problem
from agentd.negotiation import DsaNegotiator, PatrolNegotiator, make_negotiator
from agentd.negotiation.base import Proposal
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd.planning.patrol import Start, plan_patrol, predicted_cost, structure, eci_rate
from sitl.batch import LinkModel, NegotiatorStrategy, simulate
from sitl.batch.scenarios import paper_mission


def paper_problem(seed: int = 0) -> Problem:
    return Problem(paper_mission(seed), FreeSpace())


def starts_at_home(pb: Problem, now: int = 0) -> dict[int, Start]:
    return {v: Start(vehicle=v, ready=now, steps_to=tuple(pb.legs_from(h)[1])) for v, h in pb.homes.items()}


def test_uniform_targets_share_one_route_visiting_each_target_once() -> None:
    pb = paper_problem(3)
    routes, counts, cost = structure(pb, range(pb.n), 4, 0)
    assert len(routes) == 1 and counts == [4]
    assert sorted(routes[0]) == list(range(pb.n))
    assert cost == pytest.approx(predicted_cost(pb, routes[0], 4, eci_rate(pb, 0)))


def test_likely_targets_get_extra_visits_that_lower_the_prediction() -> None:
    mission = paper_mission(5)
    hot = {2, 7, 11}
    targets = tuple(replace(t, p_e=PiecewiseRate(starts=(0.0,), values=(1e-3 if k in hot else 1e-4,)))
                    for k, t in enumerate(mission.targets))
    pb = Problem(replace(mission, targets=targets), FreeSpace())
    routes, counts, cost = structure(pb, range(pb.n), 4, 0)
    visits = [k for r in routes for k in r]
    assert all(visits.count(k) >= 2 for k in hot), visits
    assert all(visits.count(k) == 1 for k in range(pb.n) if k not in hot)
    once = sorted(set(routes[0]), key=routes[0].index)
    assert cost < predicted_cost(pb, once, counts[0], eci_rate(pb, 0))


def test_far_apart_clusters_get_a_route_each() -> None:
    rng = np.random.default_rng(1)
    centres = [(0, 0), (1000, 0), (0, 1000), (1000, 1000)]
    base = paper_mission(0)
    targets = tuple(Target(id=f"c{c}t{i}", position=(cx + float(rng.uniform(0, 20)), cy + float(rng.uniform(0, 20))),
                           p_e=base.targets[0].p_e, cost=base.targets[0].cost)
                    for c, (cx, cy) in enumerate(centres) for i in range(5))
    mission = replace(base, targets=targets, roi=((-50, -50), (1100, -50), (1100, 1100), (-50, 1100)),
                      vehicles=tuple(Vehicle(id=i + 1, home=(500.0, 500.0)) for i in range(4)))
    pb = Problem(mission, FreeSpace())
    routes, counts, _ = structure(pb, range(pb.n), 4, 0)
    assert len(routes) == 4 and counts == [1, 1, 1, 1]
    assert sorted({k // 5 for k in r} == {r[0] // 5} for r in routes) == [True] * 4


def test_plan_is_the_same_for_the_same_inputs() -> None:
    pb = paper_problem(7)
    a = plan_patrol(pb, starts_at_home(pb), 0)
    b = plan_patrol(paper_problem(7), starts_at_home(pb), 0)
    assert a == b


def test_vehicles_are_spaced_evenly_so_every_gap_is_cycle_over_n() -> None:
    pb = paper_problem(2)
    result = simulate(pb, NegotiatorStrategy(pb, 2, kind="patrol"), 1200)
    per_target: dict[int, list[int]] = {}
    for t, _, k in result.log:
        per_target.setdefault(k, []).append(t)
    cycle = plan_patrol(pb, starts_at_home(pb), 0).groups[0].cycle
    for k, ts in per_target.items():
        gaps = np.diff(sorted(t for t in ts if t > 400))
        assert np.abs(gaps - cycle / 4).max() <= 1.5, (k, gaps, cycle)  # whole steps: within a step and a half


class Recording(NegotiatorStrategy):
    """The patrol strategy, recording who is committed to what at every decision."""

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        self.double: list[tuple[int, int]] = []

    def decide(self, now, situations, previous, last_obs):  # type: ignore[no-untyped-def]
        out = super().decide(now, situations, previous, last_obs)
        held: dict[int, int] = {}
        for vid, it in out.items():
            k = it.committed_target
            if k is not None:
                if k in held:
                    self.double.append((now, k))
                held[k] = vid
        return out


@pytest.mark.parametrize("link", [LinkModel(), LinkModel(drop=0.3), LinkModel(delay=0.5, reorder=True)])
def test_no_two_vehicles_committed_to_one_target_even_over_a_bad_link(link: LinkModel) -> None:
    for seed in range(3):
        pb = paper_problem(seed)
        strategy = Recording(pb, seed, kind="patrol", link=link)
        result = simulate(pb, strategy, 600)
        assert not strategy.double, strategy.double
        assert len(result.log) > 40


def test_the_mission_chooses_the_negotiator() -> None:
    pb = paper_problem(0)
    assert isinstance(make_negotiator("patrol", pb, 1, rng=random.Random(0)), PatrolNegotiator)
    assert isinstance(make_negotiator(NegotiationKind.DSA, pb, 1, rng=random.Random(0)), DsaNegotiator)
    assert pb.mission.negotiation.kind is NegotiationKind.PATROL
    with pytest.raises(ValueError):
        make_negotiator("auction", pb, 1, rng=random.Random(0))
    with pytest.raises(PlanningError):
        PatrolNegotiator(pb, 99)


def test_two_vehicles_taking_one_target_in_one_epoch_leave_it_to_exactly_one() -> None:
    """Plans that disagree (each thinks it alone flies the route) still give one commitment when both hear each other."""
    from agentd.planning.itinerary import VehicleSituation
    from agentd.planning.patrol import Group, PatrolPlan, _phases

    pb = paper_problem(4)
    route = (0, 1, 2)
    phase, cycle = _phases(pb, route)
    negs = {}
    for vid in (1, 2):
        neg = PatrolNegotiator(pb, vid, builder=None)
        plan = PatrolPlan(groups=(Group(route=route, phase=tuple(phase), cycle=cycle, vehicles=(vid,), origin=0),),
                          predicted=0.0)
        neg.install(plan, ("disagreeing", vid))
        negs[vid] = neg
    home = pb.homes[1]
    for now in range(cycle):  # both wait for their (identical) slot, then are due in the same epoch
        sends = {vid: n.begin(epoch=now, now=now, situation=VehicleSituation(vehicle=vid, position=home, fuel=100.0),
                              previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2})) for vid, n in negs.items()}
        if any(s.proposal.taking for s in sends.values()):
            break
        for vid, n in negs.items():
            assert n.on_proposals([sends[3 - vid].proposal], alive=frozenset({1, 2})).outcome.waiting
    assert all(s.proposal.taking for s in sends.values())  # both due at once, for the same target
    assert len({s.proposal.itinerary.visits[0].target for s in sends.values()}) == 1
    outcomes = {vid: n.on_proposals([sends[3 - vid].proposal], alive=frozenset({1, 2})).outcome
                for vid, n in negs.items()}
    assert sorted(o.itinerary.committed for o in outcomes.values()) == [False, True]


def _shared_route_pair(pb: Problem, route: tuple[int, ...] = (0, 1, 2)) -> tuple[dict[int, PatrolNegotiator], int]:
    """Vehicles 1 and 2, each with the same one-vehicle plan over ``route`` (plans that disagree); its cycle."""
    from agentd.planning.patrol import Group, PatrolPlan, _phases

    phase, cycle = _phases(pb, route)
    negs = {}
    for vid in (1, 2):
        neg = PatrolNegotiator(pb, vid, builder=None)
        neg.install(PatrolPlan(groups=(Group(route=route, phase=tuple(phase), cycle=cycle, vehicles=(vid,), origin=0),),
                               predicted=0.0), ("disagreeing", vid))
        negs[vid] = neg
    return negs, cycle


class _Flyer:
    """A vehicle's situation over steps: flies its commitment, then sits on the target it observed."""

    def __init__(self, vid: int, position: tuple[float, float]) -> None:
        self.vid, self.position, self.committed, self.at = vid, position, None, None

    def situation(self, pb: Problem, now: int) -> VehicleSituation:
        if self.committed is not None and now >= self.committed.done:
            self.at, self.position, self.committed = self.committed.target, pb.positions[self.committed.target], None
        return VehicleSituation(vehicle=self.vid, position=self.position, fuel=100.0, committed=self.committed,
                                at_target=None if self.committed else self.at)

    def decided(self, outcome) -> None:
        if outcome.itinerary.committed and self.committed is None:
            self.committed = outcome.itinerary.visits[0]


def _until_both_take(pb: Problem, negs: dict[int, PatrolNegotiator], cycle: int) -> tuple[int, dict]:
    home = pb.homes[1]
    for now in range(cycle):
        sends = {vid: n.begin(epoch=now, now=now, situation=VehicleSituation(vehicle=vid, position=home, fuel=100.0),
                              previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2})) for vid, n in negs.items()}
        if all(s.proposal.taking for s in sends.values()):
            return now, sends
        for vid, n in negs.items():
            n.on_proposals([sends[3 - vid].proposal], alive=frozenset({1, 2}))
    raise AssertionError("the two vehicles were never due together")


def test_a_claim_that_won_blocks_its_target_though_the_claimant_falls_silent() -> None:
    """Vehicle 1 wins a target and freezes before its next proposal: 2 must never fly there while 1 is silent."""
    pb = paper_problem(4)
    negs, cycle = _shared_route_pair(pb)
    now, sends = _until_both_take(pb, negs, cycle)
    target = sends[1].proposal.itinerary.visits[0].target
    first = {vid: n.on_proposals([sends[3 - vid].proposal], alive=frozenset({1, 2})).outcome for vid, n in negs.items()}
    assert first[1].itinerary.committed and not first[2].itinerary.committed  # equal times: the lower id
    flyer, taken = _Flyer(2, pb.homes[2]), []
    for step in range(now + 1, now + 3 * cycle):  # vehicle 1 is frozen: no proposal, out of sight after its lease
        n = negs[2]
        n.begin(epoch=step, now=step, situation=flyer.situation(pb, step), previous=None, last_obs=[0] * pb.n,
                alive=frozenset({2}))
        out = n.on_proposals([], alive=frozenset({2})).outcome
        flyer.decided(out)
        if out.itinerary.committed and out.itinerary.visits:
            taken.append(out.itinerary.visits[0].target)
    assert taken and target not in taken, (target, taken)  # it works on, never at the frozen vehicle's target


def test_a_peer_back_in_sight_is_heard_before_a_new_commitment() -> None:
    """A peer reappears (a healed cut): a due vehicle holds until that peer's proposal arrives, at most 3 epochs."""
    from agentd.negotiation.patrol import REJOIN_WAIT_EPOCHS

    pb = paper_problem(4)
    negs, cycle = _shared_route_pair(pb)
    neg = negs[2]
    home = pb.homes[2]
    due = None
    for now in range(cycle):  # alone: find the epoch its first visit is due
        sit = VehicleSituation(vehicle=2, position=home, fuel=100.0)
        if neg.begin(epoch=now, now=now, situation=sit, previous=None, last_obs=[0] * pb.n,
                     alive=frozenset({2})).proposal.taking:
            due = now
            break
        neg.on_proposals([], alive=frozenset({2}))
    assert due is not None
    # vehicle 1 comes into sight at the due epoch, its proposals not through yet: hold
    for k in range(REJOIN_WAIT_EPOCHS):
        neg.begin(epoch=due + k, now=due + k, situation=VehicleSituation(vehicle=2, position=home, fuel=100.0),
                  previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2}))
        out = neg.on_proposals([], alive=frozenset({1, 2})).outcome
        assert out.waiting and not out.itinerary.committed, k
    assert neg.rejoin_waits == REJOIN_WAIT_EPOCHS
    # bounded: past the wait the vehicle goes on with what it knows (its next slot, the one it waited past is gone)
    for now in range(due + REJOIN_WAIT_EPOCHS, due + REJOIN_WAIT_EPOCHS + cycle):
        neg.begin(epoch=now, now=now, situation=VehicleSituation(vehicle=2, position=home, fuel=100.0),
                  previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2}))
        if neg.on_proposals([], alive=frozenset({1, 2})).outcome.itinerary.committed:
            break
    else:
        raise AssertionError("the vehicle never went on after the bounded wait")
    assert neg.rejoin_waits == REJOIN_WAIT_EPOCHS
    # and once its proposal arrived, nothing waits for it
    other = PatrolNegotiator(pb, 2, builder=None)
    other.install(neg.plan, ("same",))
    for now in range(due + 1):
        sit = VehicleSituation(vehicle=2, position=home, fuel=100.0)
        other.begin(epoch=now, now=now, situation=sit, previous=None, last_obs=[0] * pb.n,
                    alive=frozenset({2}) if now < due else frozenset({1, 2}))
        heard = [Proposal(vehicle=1, epoch=now, round=1, itinerary=Itinerary(vehicle=1))] if now == due else []
        out = other.on_proposals(heard, alive=frozenset({2}) if now < due else frozenset({1, 2})).outcome
    assert out.itinerary.committed and other.rejoin_waits == 0


def _exchange_epoch(pb: Problem, negs: dict[int, PatrolNegotiator], epoch: int, obs: dict[int, list[int]],
                    together: bool = True, peers: dict[int, dict[int, VehicleSituation]] | None = None) -> dict:
    """One epoch of vehicles sitting at home; ``together``: they see and hear each other, else each is alone.

    ``peers``: per vehicle, what it believes of its peers' situations (default: nothing beyond their homes).
    """
    def alive(vid: int) -> frozenset[int]:
        return frozenset(negs) if together else frozenset({vid})

    sends = {vid: n.begin(epoch=epoch, now=epoch, situation=VehicleSituation(vehicle=vid, position=pb.homes[vid],
                                                                             fuel=100.0),
                          previous=None, last_obs=obs[vid], alive=alive(vid), peers=(peers or {}).get(vid))
             for vid, n in negs.items()}
    for vid, n in negs.items():
        n.on_proposals([s.proposal for v, s in sends.items() if v != vid and together], alive=alive(vid))
    return sends


def test_an_observation_still_in_flight_does_not_split_the_plans() -> None:
    """Vehicle 1 has just observed a target, 2 has not heard yet: with the lag they plan alike, without it not."""
    pb = paper_problem(4)
    for lag, agree in ((2, True), (0, False)):
        negs = {vid: PatrolNegotiator(pb, vid, align=2, lag=lag) for vid in (1, 2)}
        _exchange_epoch(pb, negs, 8, {1: [0] * pb.n, 2: [0] * pb.n}, together=False)
        seen = [0] * pb.n
        seen[3] = 9  # observed at step 9: vehicle 1 knows at once, vehicle 2 a link delay later
        _exchange_epoch(pb, negs, 10, {1: seen, 2: [0] * pb.n})  # they meet: a plan for both
        planned = {vid: n.plan_inputs.last_obs for vid, n in negs.items()}
        assert (planned[1] == planned[2]) is agree, (lag, planned)


def test_peers_announcing_other_plans_plan_again_together() -> None:
    """Plans that disagree (knowledge differed at the re-plan) are announced; after 3 epochs both rebuild, then agree."""
    from agentd.negotiation.patrol import DISAGREE_EPOCHS

    pb = paper_problem(4)
    negs = {vid: PatrolNegotiator(pb, vid, align=2) for vid in (1, 2)}
    obs = {1: [0] * pb.n, 2: [0] * pb.n}
    stale_view = {2: {1: VehicleSituation(vehicle=1, position=pb.positions[3], fuel=100.0)}}  # 2's view of 1: old
    first = _exchange_epoch(pb, negs, 2, obs, peers=stale_view)
    assert first[1].proposal.plan != first[2].proposal.plan
    epoch, digests = 3, []
    while epoch < 3 + 2 * DISAGREE_EPOCHS:  # from now on both know it alike
        sends = _exchange_epoch(pb, negs, epoch, obs)
        digests.append((epoch, sends[1].proposal.plan == sends[2].proposal.plan))
        epoch += 1
    assert digests[-1][1], digests  # they agree again
    assert all(n.disagreement_replans == 1 for n in negs.values())
    assert all(n.disagreements >= DISAGREE_EPOCHS for n in negs.values())


def test_two_vehicles_holding_one_target_after_a_cut_leave_it_to_exactly_one() -> None:
    """Each half of a partition sent a vehicle to one target; once they hear each other, the later one lets go."""
    pb = paper_problem(4)
    negs = {vid: PatrolNegotiator(pb, vid) for vid in (1, 2)}
    held = {1: Visit(target=3, arrive=40, done=41), 2: Visit(target=3, arrive=37, done=38)}  # 2 completes first
    sends = {vid: n.begin(epoch=30, now=30, situation=VehicleSituation(vehicle=vid, position=pb.homes[vid], fuel=100.0,
                                                                       committed=held[vid]),
                          previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2})) for vid, n in negs.items()}
    out = {vid: n.on_proposals([sends[3 - vid].proposal], alive=frozenset({1, 2})).outcome for vid, n in negs.items()}
    assert out[2].itinerary.committed and out[2].itinerary.visits[0].target == 3
    assert not out[1].itinerary.committed and not out[1].itinerary.visits
    assert (negs[1].released, negs[2].released) == (1, 0)
    # a peer's commitment known only from an old proposal (not heard this epoch) releases nothing
    again = negs[2].begin(epoch=31, now=31, situation=VehicleSituation(vehicle=2, position=pb.homes[2], fuel=100.0,
                                                                       committed=Visit(target=3, arrive=50, done=51)),
                          previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2}))
    assert again.proposal.itinerary.committed
    assert negs[2].on_proposals([], alive=frozenset({1, 2})).outcome.itinerary.committed


def test_targets_not_observed_yet_count_alike_on_vehicles_that_joined_apart() -> None:
    """Each daemon's "not observed yet" value is when it accepted the mission; plans must not depend on it."""
    pb = paper_problem(4)
    negs = {vid: PatrolNegotiator(pb, vid, align=2, lag=2) for vid in (1, 2)}
    accepted = {1: 10, 2: 13}  # vehicle 2 got the mission 3 s later
    for vid, n in negs.items():
        n.unobserved = accepted[vid]
    _exchange_epoch(pb, negs, 20, {vid: [accepted[vid]] * pb.n for vid in negs})
    assert negs[1].plan_inputs.last_obs == negs[2].plan_inputs.last_obs


def test_a_disagreement_that_replanning_does_not_cure_is_replanned_ever_less_often() -> None:
    """A peer that keeps flying another plan (another copy of the mission, other members in sight): back off."""
    from agentd.negotiation.patrol import DISAGREE_REPLAN_EPOCHS

    pb = paper_problem(4)
    neg = PatrolNegotiator(pb, 1, align=2)
    epochs = 40 * DISAGREE_REPLAN_EPOCHS
    for epoch in range(epochs):
        neg.begin(epoch=epoch, now=epoch, situation=VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0),
                  previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2}))
        odd = Proposal(vehicle=2, epoch=epoch, round=1, itinerary=Itinerary(vehicle=2), plan=12345)
        neg.on_proposals([odd], alive=frozenset({1, 2}))
    # without the back-off: one re-plan every DISAGREE_REPLAN_EPOCHS (40); with it: 10, 20, 40, 80, 160, 160 ...
    assert 3 <= neg.disagreement_replans <= 6, neg.disagreement_replans
    assert neg.disagreements == epochs


def test_joining_a_slot_does_not_begin_with_the_target_just_observed() -> None:
    """After a re-plan a vehicle sitting on a target it has just observed starts its slot with the next one."""
    pb = paper_problem(4)
    negs, cycle = _shared_route_pair(pb)
    neg = negs[1]
    route = neg.plan.groups[0].route
    k = route[0]
    now = 3 * cycle
    seen = [0] * pb.n
    seen[k] = now - 1  # observed a step ago, by this vehicle, which still sits on it
    send = neg.begin(epoch=now, now=now, situation=VehicleSituation(vehicle=1, position=pb.positions[k], fuel=100.0,
                                                                    at_target=k),
                     previous=None, last_obs=seen, alive=frozenset({1}))
    assert send.proposal.itinerary.visits and send.proposal.itinerary.visits[0].target != k


def _stale_target(pb: Problem) -> tuple[PatrolNegotiator, int, int]:
    """Vehicle 1's negotiator, the first target of its route, and the steps after which that target is stale."""
    from agentd.negotiation.patrol import STALE_FACTOR, STALE_SLACK_STEPS

    neg = _shared_route_pair(pb)[0][1]
    k = neg.plan.groups[0].route[0]
    gap = neg._gaps[k]
    return neg, k, int(max(STALE_FACTOR * gap, gap + STALE_SLACK_STEPS))


def test_a_target_held_on_a_long_leg_is_not_stale_until_that_visit_is_itself_late() -> None:
    """After a plan a vehicle may fly a minute to its slot; re-planning meanwhile sent the fleet on new first legs."""
    from agentd.negotiation.patrol import HELD_LATE_STEPS

    pb = paper_problem(4)
    neg, k, stale = _stale_target(pb)
    held = Visit(target=k, arrive=4 * stale, done=4 * stale + pb.t_obs)  # committed, on a long leg

    def epoch(now: int, committed: Visit | None = held) -> None:
        seen = [now - 1] * pb.n
        seen[k] = 0  # never observed: stale by its gap alone from step ``stale`` on
        neg.begin(epoch=now, now=now, situation=VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0,
                                                                 committed=committed),
                  previous=None, last_obs=seen, alive=frozenset({1}))

    epoch(2 * stale)
    assert neg.stale_plans == 0  # held, and not late
    epoch(held.done + max(stale, HELD_LATE_STEPS) - 1)
    assert neg.stale_plans == 0  # held, late (a climb to a high layer first), but not that late
    epoch(held.done + max(stale, HELD_LATE_STEPS) + 1)
    assert neg.stale_plans == 1  # held, but that visit is stale itself: the plan is not serving it


def test_a_target_a_peer_holds_is_not_stale_while_that_visit_is_on_time() -> None:
    pb = paper_problem(4)
    neg, k, stale = _stale_target(pb)
    now = 2 * stale
    seen = [now - 1] * pb.n
    seen[k] = 0
    peer = Itinerary(vehicle=2, visits=(Visit(target=k, arrive=now + 50, done=now + 50 + pb.t_obs),), committed=True)
    situation = VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0)
    before = stale - 2  # not stale yet: the peer announces its commitment
    neg.begin(epoch=before, now=before, situation=situation, previous=None, last_obs=seen, alive=frozenset({1, 2}))
    neg.on_proposals([Proposal(vehicle=2, epoch=before, round=1, itinerary=peer)], alive=frozenset({1, 2}))
    assert neg.stale_plans == 0
    neg.begin(epoch=now, now=now, situation=situation, previous=None, last_obs=seen, alive=frozenset({1, 2}))
    assert neg.stale_plans == 0


def test_a_member_out_of_sight_for_a_moment_does_not_replan() -> None:
    """A lossy link drops a peer's token for a second: kept among the members, the plan (and the slots) stay."""
    pb = paper_problem(4)
    neg = PatrolNegotiator(pb, 1)
    sit = VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0)
    neg.begin(epoch=0, now=0, situation=sit, previous=None, last_obs=[0] * pb.n, alive=frozenset({1, 2}))
    neg.on_proposals([], alive=frozenset({1, 2}))
    plan = neg.plan
    neg.begin(epoch=1, now=1, situation=sit, previous=None, last_obs=[0] * pb.n, alive=frozenset({1}),
              members=frozenset({1, 2}))
    assert neg.plan is plan  # out of sight, still a member
    neg.on_proposals([], alive=frozenset({1}))
    neg.begin(epoch=2, now=2, situation=sit, previous=None, last_obs=[0] * pb.n, alive=frozenset({1}))
    assert neg.plan is not plan and neg.plan.slot(2) is None  # no longer a member: the plan is for vehicle 1 alone


def test_the_busiest_target_goes_stale_on_its_own_gap_though_another_gap_is_long() -> None:
    """A plan of short and long gaps: the short-gap target left unobserved is re-planned within its own bound."""
    from agentd.negotiation.patrol import STALE_FACTOR, STALE_SLACK_STEPS
    from agentd.planning.patrol import Group, PatrolPlan, _phases

    pb = paper_problem(4)
    neg = PatrolNegotiator(pb, 1, builder=None)
    route = (0, 1, 0, 2, 0, 3)  # target 0 three times per cycle, the others once
    phase, cycle = _phases(pb, route)
    neg.install(PatrolPlan(groups=(Group(route=route, phase=tuple(phase), cycle=cycle, vehicles=(1,), origin=0),),
                           predicted=0.0), ("mixed",))
    gaps = neg._gaps
    assert gaps[0] < gaps[1] / 2
    stale_0 = max(STALE_FACTOR * gaps[0], gaps[0] + STALE_SLACK_STEPS)
    sit = VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0)
    for now in range(1, int(stale_0) + 3):
        seen = [now - 1] * pb.n
        seen[0] = 0  # target 0 never observed after the plan; the others on time
        neg.begin(epoch=now, now=now, situation=sit, previous=None, last_obs=seen, alive=frozenset({1}))
        neg.on_proposals([], alive=frozenset({1}))
        if neg.stale_plans:
            break
    assert neg.stale_plans == 1 and neg.stale_reason[0] == 0
    assert stale_0 < now <= stale_0 + 2 < max(STALE_FACTOR * gaps[1], gaps[1] + STALE_SLACK_STEPS)


def test_a_target_the_plan_reaches_after_a_long_transient_is_not_stale_before_its_first_visit() -> None:
    """A fresh plan whose first visit of a long-unobserved target lies ahead: late is judged from that visit."""
    from agentd.negotiation.patrol import STALE_FACTOR, STALE_SLACK_STEPS

    pb = paper_problem(4)
    neg = PatrolNegotiator(pb, 1)
    sit = VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0)
    neg.begin(epoch=0, now=0, situation=sit, previous=None, last_obs=[0] * pb.n, alive=frozenset({1}))
    neg.on_proposals([], alive=frozenset({1}))
    first = neg.plan.first_visits()
    assert set(first) == set(neg._gaps)
    k = max(first, key=first.get)  # the target the plan reaches last
    gap = neg._gaps[k]
    late = max((STALE_FACTOR - 1) * gap, STALE_SLACK_STEPS)
    now = int(first[k] + late)  # the others observed on time, k not at all: not late yet
    seen = [now - 1] * pb.n
    seen[k] = 0
    neg.begin(epoch=now, now=now, situation=sit, previous=None, last_obs=seen, alive=frozenset({1}))
    assert neg.stale_plans == 0
    neg.on_proposals([], alive=frozenset({1}))
    neg.begin(epoch=now + 2, now=now + 2, situation=sit, previous=None, last_obs=seen, alive=frozenset({1}))
    assert neg.stale_plans == 1 and neg.stale_reason[0] == k


def _each_leaving_target_0_to_the_other(pb: Problem) -> dict[int, PatrolNegotiator]:
    """Vehicles 1 and 2 whose plans disagree with equal digests: each leaves target 0 to the other; no re-plan comes."""
    from agentd.planning.patrol import Group, PatrolPlan, _phases

    def plan(on_k: int, on_rest: int) -> PatrolPlan:
        groups = []
        for route, vid in (((0,), on_k), (tuple(range(1, pb.n)), on_rest)):
            phase, cycle = _phases(pb, route)
            groups.append(Group(route=route, phase=tuple(phase), cycle=cycle, vehicles=(vid,), origin=0))
        return PatrolPlan(groups=tuple(groups), predicted=0.0)

    negs = {}
    for vid in (1, 2):
        negs[vid] = PatrolNegotiator(pb, vid, builder=None)  # builder=None: the re-plans they ask for never come
        negs[vid].install(plan(on_k=3 - vid, on_rest=vid), ("disagreeing", vid))
    return negs


def test_a_stale_target_no_plan_serves_is_flown_to_by_the_one_member_that_can_observe_it_soonest() -> None:
    """Plans that disagree with equal digests (each vehicle's leaves target 0 to the other, as after a healed cut
    when their observations differed): no re-plan is installed here, so only the stale check's rescue can send a
    vehicle; the one that can complete a visit first goes, once, and the other never doubles it."""
    from agentd.negotiation.patrol import STALE_FACTOR, STALE_SLACK_STEPS

    pb = paper_problem(4)
    k = 0
    negs = _each_leaving_target_0_to_the_other(pb)
    flyers = {vid: _Flyer(vid, pb.homes[vid]) for vid in negs}
    seen = [0] * pb.n
    went: list[tuple[int, int, int]] = []  # (vehicle, step taken, completion) of each commitment to k
    stale_at = None
    for now in range(1, 600):
        for f in flyers.values():
            if f.committed is not None and now >= f.committed.done:
                seen[f.committed.target] = f.committed.done
        sits = {vid: f.situation(pb, now) for vid, f in flyers.items()}
        sends = {vid: n.begin(epoch=now, now=now, situation=sits[vid], previous=None, last_obs=list(seen),
                              alive=frozenset({1, 2}), peers={3 - vid: sits[3 - vid]}) for vid, n in negs.items()}
        if stale_at is None and any(n.stale_plans for n in negs.values()):
            stale_at = now
            busy_until = {vid: f.committed.done if f.committed else now for vid, f in flyers.items()}
        for vid, n in negs.items():
            out = n.on_proposals([sends[3 - vid].proposal], alive=frozenset({1, 2})).outcome
            if out.itinerary.committed and flyers[vid].committed is None and out.itinerary.visits[0].target == k:
                went.append((vid, now, out.itinerary.visits[0].done))
            flyers[vid].decided(out)
    assert stale_at is not None, "the plans left target 0 to nobody: it must go stale"
    assert went, "nobody flew to the stale target"
    # at once (after the commitment the rescuer was flying, if any), not after another plan
    assert went[0][1] <= max(stale_at, busy_until[went[0][0]]) + 2, (went[0], stale_at, busy_until)
    # the plans never heal here, so the target goes stale again after each visit: each time one vehicle goes
    assert sum(n.rescues for n in negs.values()) == len(went) > 1, ([n.rescues for n in negs.values()], went)
    spans = sorted((t, done, vid) for vid, t, done in went)
    assert all(b[0] >= a[1] for a, b in zip(spans, spans[1:])), f"two vehicles at target 0 at once: {spans}"
    gap = negs[1]._gaps[k]
    bound = max(STALE_FACTOR * gap, gap + STALE_SLACK_STEPS) + max(max(row) for row in pb.leg_steps) + pb.t_obs + 2
    visits = [done for _, _, done in spans]
    assert max(b - a for a, b in zip(visits, visits[1:])) <= bound, (visits, bound)


def test_a_vehicle_back_from_missed_epochs_hears_the_fleet_before_it_rescues_a_stale_target() -> None:
    """Thawed after a freeze, a vehicle's view is old (news still queued): it re-plans at once, rescues 2 epochs on."""
    from agentd.negotiation.patrol import RESUME_QUIET_EPOCHS

    pb = paper_problem(4)
    neg = _each_leaving_target_0_to_the_other(pb)[1]
    alone = frozenset({1})

    def epoch(now: int) -> bool:
        sit = VehicleSituation(vehicle=1, position=pb.homes[1], fuel=100.0)
        taking = neg.begin(epoch=now, now=now, situation=sit, previous=None, last_obs=[0] * pb.n, alive=alone)
        neg.on_proposals([], alive=alone)
        return taking.proposal.taking and taking.proposal.itinerary.visits[-1].target == 0

    epoch(1)
    back = 400  # far past target 0's stale point: frozen all that time
    assert not epoch(back) and neg.stale_plans == 1 and neg.rescues == 0  # stale, planning again; no rescue yet
    for now in range(back + 1, back + RESUME_QUIET_EPOCHS):
        assert not epoch(now) and neg.rescues == 0
    assert epoch(back + RESUME_QUIET_EPOCHS) and neg.rescues == 1  # still stale once it has heard the fleet: go


def test_a_vehicle_alone_on_its_route_and_late_flies_on_at_once_instead_of_waiting_for_its_schedule() -> None:
    """Real flight runs late (uploads, turns, a slow link); with no peer on the route to keep spacing with, waiting
    out most of a cycle for the next scheduled time only leaves the route's targets unobserved longer."""
    from agentd.planning.patrol import Group, PatrolPlan, _phases

    pb = paper_problem(4)
    route = (0, 1, 2)
    phase, cycle = _phases(pb, route)
    neg = PatrolNegotiator(pb, 1, builder=None, slack=2)
    neg.install(PatrolPlan(groups=(Group(route=route, phase=tuple(phase), cycle=cycle, vehicles=(1,), origin=0),),
                           predicted=0.0), ("alone",))
    flyer, alone, late_by = _Flyer(1, pb.homes[1]), frozenset({1}), cycle // 2
    taken: list[tuple[int, int, int]] = []  # (step taken, target, completion)
    delayed = False
    for now in range(1, 4 * cycle):
        sit = flyer.situation(pb, now)
        neg.begin(epoch=now, now=now, situation=sit, previous=None, last_obs=[0] * pb.n, alive=alone)
        out = neg.on_proposals([], alive=alone).outcome
        if out.itinerary.committed and flyer.committed is None:
            v = out.itinerary.visits[0]
            if len(taken) == 1 and not delayed:  # the second visit arrives half a cycle late
                v, delayed = Visit(target=v.target, arrive=v.arrive + late_by, done=v.done + late_by), True
            flyer.committed = v
            taken.append((now, v.target, v.done))
            if delayed and len(taken) == 3:
                break
    assert len(taken) == 3, taken
    # the next visit is taken as soon as the late one is over (the epoch after), not most of a cycle later
    assert taken[2][0] - taken[1][2] <= 1, (taken, cycle)
