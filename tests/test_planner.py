"""Micro-level planner: window, anytime behaviour, fuel reserve, conflict-free set."""

from __future__ import annotations

import heapq
import random
from dataclasses import replace

import pytest

from agentd.errors import PlanningError
from agentd.model.geometry import Geometry
from agentd.model.mission import FuelConfig, PlannerConfig, Rank
from agentd.model.problem import FreeSpace, Problem
from agentd.model.template import load_mission
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd.planning.micro import PlanRequest, best_plan, library, plan
from sitl.batch.scenarios import paper_mission


def request(problem: Problem, **kw) -> PlanRequest:
    sit = kw.pop("situation", VehicleSituation(vehicle=1, position=(20.0, 20.0), fuel=100.0))
    base = dict(now=0, situation=sit, candidates=frozenset(range(problem.n)), last_obs=[0] * problem.n)
    base.update(kw)
    return PlanRequest(**base)


def test_itinerary_stays_in_window_and_uses_candidates_only(paper_problem: Problem) -> None:
    cands = frozenset(range(0, paper_problem.n, 2))
    it = best_plan(paper_problem, request(paper_problem, candidates=cands, now=100, last_obs=[50] * paper_problem.n))
    assert it.visits, "a vehicle with 10 free targets plans something"
    assert {v.target for v in it.visits} <= cands
    assert all(v.done <= 100 + paper_problem.t_w for v in it.visits)
    assert len({v.target for v in it.visits}) == len(it.visits)
    times = [v.arrive for v in it.visits]
    assert times == sorted(times)


def test_anytime_candidates_improve_monotonically(paper_problem: Problem) -> None:
    found = list(plan(paper_problem, request(paper_problem, max_expansions=200)))
    scores = [it.score for it in found]
    assert scores == sorted(scores) and len(found) > 2
    # a generator cut early keeps a valid, worse-or-equal itinerary
    gen = plan(paper_problem, request(paper_problem, max_expansions=200))
    first_two = [next(gen), next(gen)]
    assert first_two[-1].score <= found[-1].score
    assert len(library(paper_problem, request(paper_problem), size=3)) <= 3


def test_eta_matches_leg_times(paper_problem: Problem) -> None:
    it = best_plan(paper_problem, request(paper_problem))
    pos = (20.0, 20.0)
    t = 0
    for v in it.visits:
        t += paper_problem.steps_for(FreeSpace().distance(pos, paper_problem.positions[v.target]))
        assert v.arrive == t and v.done == t + paper_problem.t_obs
        t, pos = v.done, paper_problem.positions[v.target]


def test_committed_visit_is_kept_first(paper_problem: Problem) -> None:
    committed = Visit(target=3, arrive=5, done=6)
    sit = VehicleSituation(vehicle=1, position=(20.0, 20.0), fuel=100.0, committed=committed)
    it = best_plan(paper_problem, request(paper_problem, situation=sit))
    assert it.committed and it.visits[0] == committed
    assert 3 not in [v.target for v in it.visits[1:]]


def test_fuel_reserve_to_get_home_is_honoured() -> None:
    mission = replace(paper_mission(1), fuel=FuelConfig(capacity=60.0, burn_per_m=1.0, f_min=10.0))
    problem = Problem(mission, FreeSpace())
    home = mission.home(1)
    it = best_plan(problem, request(problem, situation=VehicleSituation(vehicle=1, position=home, fuel=60.0)))
    flown, pos = 0.0, home
    for v in it.visits:
        flown += FreeSpace().distance(pos, problem.positions[v.target])
        pos = problem.positions[v.target]
    assert 60.0 - flown - FreeSpace().distance(pos, home) >= 10.0 - 1e-9


def test_no_candidates_gives_the_empty_itinerary(paper_problem: Problem) -> None:
    it = best_plan(paper_problem, request(paper_problem, candidates=frozenset()))
    assert it.visits == ()


def test_bad_budget_is_rejected(paper_problem: Problem) -> None:
    with pytest.raises(PlanningError, match="max_expansions"):
        request(paper_problem, max_expansions=0)


def test_rate_ranking_prefers_utility_per_step_and_reports_the_span(paper_problem: Problem) -> None:
    from agentd.model.mission import PlannerConfig, Rank

    rated = Problem(replace(paper_problem.mission, planner=PlannerConfig(rank=Rank.RATE)), FreeSpace())
    req = request(paper_problem, now=100, last_obs=[0] * paper_problem.n)
    total, rate = best_plan(paper_problem, req), best_plan(rated, req)
    assert total.visits and rate.visits
    for it in (total, rate):  # span: from the start (now) to the last observation's completion
        assert it.span == it.visits[-1].done - 100
    # each ranking's pick is the best of the candidates by its own merit, and the two disagree here
    every = list(plan(paper_problem, replace(req, max_expansions=48))) + list(plan(rated, req))
    assert total.merit(Rank.TOTAL) == pytest.approx(max(it.merit(Rank.TOTAL) for it in every))
    assert rate.merit(Rank.RATE) == pytest.approx(max(it.merit(Rank.RATE) for it in every))
    assert rate.merit(Rank.RATE) > total.merit(Rank.RATE) and total.score > rate.score
    assert len(rate.visits) < len(total.visits)
    anytime = [it.merit(Rank.RATE) for it in plan(rated, req)]
    assert anytime == sorted(anytime)  # still anytime: every yield improves on the last, by the rank in force


def test_candidates_outside_the_problem_are_rejected_by_name(paper_problem: Problem) -> None:
    with pytest.raises(PlanningError, match=r"candidate targets \[20\]"):
        best_plan(paper_problem, request(paper_problem, candidates=frozenset({1, 20})))
    with pytest.raises(PlanningError, match=r"candidate targets \[-1\]"):
        next(plan(paper_problem, request(paper_problem, candidates=frozenset({-1, 2}))))


def plain_search(problem: Problem, req: PlanRequest) -> list[Itinerary]:
    """The best-first search of agentd.planning.micro written plainly: every candidate tested at every node.

    The planner's shortcuts (the reachable prefix by bisection, children queued as
    tuples, gain inline from its cached sums) must give exactly these itineraries.
    """
    sit, window_end, burn = req.situation, req.now + problem.t_w, problem.fuel.burn_per_m
    prefix: tuple[Visit, ...] = ()
    fuel = sit.fuel
    if sit.committed is not None:
        prefix, start, at = (sit.committed,), sit.committed.done, sit.committed.target
        if sit.at_target != at:
            fuel -= burn * problem.geometry.distance(sit.position, problem.positions[at])
    else:
        start, at = req.now, (sit.at_target if sit.at_target is not None else -1)
    first = (problem.leg_m[at], problem.leg_steps[at], problem.leg_exposure[at]) if at >= 0 \
        else problem.legs_from(sit.position)
    candidates = sorted(k for k in req.candidates if k != at and k not in {v.target for v in prefix})
    home_m = problem.home_m[sit.vehicle]

    def itinerary(node: tuple) -> Itinerary:
        utility, exposure, metres, time, _, _, visits = node
        return Itinerary(vehicle=sit.vehicle, visits=prefix + visits, committed=bool(prefix), utility=utility,
                         exposure=exposure, flight_m=metres, span=time - start)

    root = (0.0, 0.0, 0.0, start, at, fuel, ())
    found, best, counter, heap, expansions = [itinerary(root)], 0.0, 0, [(0.0, 0, root)], 0
    while heap and expansions < req.max_expansions:
        _, _, node = heapq.heappop(heap)
        expansions += 1
        utility0, exposure0, metres0, time, here, fuel0, visits = node
        row_m, row_steps, row_x = (problem.leg_m[here], problem.leg_steps[here], problem.leg_exposure[here]) \
            if here >= 0 else first
        for k in candidates:
            if k in {v.target for v in visits}:
                continue
            arrive = time + row_steps[k]
            done = arrive + problem.t_obs
            fuel_left = fuel0 - burn * row_m[k]
            if done > window_end or (problem.fuel.enabled and fuel_left - burn * home_m[k] < problem.fuel.f_min):
                continue
            utility = utility0 + problem.utility.gain(k, req.last_obs[k], done, window_end)
            exposure = exposure0 + row_x[k]
            child = (utility, exposure, metres0 + row_m[k], done, k, fuel_left,
                     visits + (Visit(target=k, arrive=arrive, done=done),))
            rate = (utility - exposure) / (done - start + 1)
            merit = rate if problem.rank is Rank.RATE else utility - exposure
            if merit > best:
                best = merit
                found.append(itinerary(child))
            counter += 1
            heapq.heappush(heap, (-rate, counter, child))
    return found


def test_the_search_finds_exactly_what_the_plain_search_finds(paper_problem: Problem) -> None:
    zoned = load_mission("deploy/missions/fleet16-200.yaml")  # zones, a threat, fuel, piecewise and linear rates
    zoned = replace(zoned, targets=zoned.targets[:60])
    problems = [paper_problem, Problem(zoned, Geometry.from_mission(zoned)),
                Problem(replace(paper_problem.mission, planner=PlannerConfig(rank=Rank.RATE)),
                        FreeSpace())]
    rng = random.Random(7)
    for problem in problems:
        side = 3000.0 if problem.n > 20 else 40.0
        for _ in range(40):
            now = rng.randrange(0, 800)
            vid = rng.choice(sorted(problem.homes))
            here = (rng.uniform(0, side), rng.uniform(0, side))
            if hasattr(problem.geometry, "nearest_free"):
                here = problem.geometry.nearest_free(here)
            k = rng.randrange(problem.n)
            fuel = rng.choice([1e9, rng.uniform(0.0, 3000.0)])
            situation = rng.choice([
                VehicleSituation(vehicle=vid, position=here, fuel=fuel),
                VehicleSituation(vehicle=vid, position=problem.positions[k], fuel=fuel, at_target=k),
                VehicleSituation(vehicle=vid, position=here, fuel=fuel,
                                 committed=Visit(target=k, arrive=now + 5, done=now + 5 + problem.t_obs)),
            ])
            ahead = rng.choice([1, 40])  # sometimes observations later than now: gain's other branches
            last_obs = [rng.randrange(0, now + ahead) for _ in range(problem.n)]
            req = PlanRequest(now=now, situation=situation, last_obs=last_obs,
                              candidates=frozenset(j for j in range(problem.n) if rng.random() < 0.7),
                              max_expansions=rng.choice([1, 10, 48, 150]))
            expected = plain_search(problem, req)
            assert list(plan(problem, req)) == expected
            assert best_plan(problem, req) == expected[-1]


def test_visits_are_shared_and_still_validated() -> None:
    # the planners take their visits from one memo: equal to a fresh Visit, one object per visit
    from agentd.planning.itinerary import visit

    a = visit(3, 10, 11)
    assert a == Visit(target=3, arrive=10, done=11) and visit(3, 10, 11) is a and visit(3, 10, 12) is not a
    with pytest.raises(ValueError):
        visit(3, 12, 11)
