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
from agentd.planning.patrol import Start, plan_patrol, predicted_cost, structure, eci_rate
from sitl.batch import LinkModel, NegotiatorStrategy, simulate
from sitl.scenarios import paper_mission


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
