"""Micro-level planner: window, anytime behaviour, fuel reserve, conflict-free set."""

from __future__ import annotations

from dataclasses import replace

import pytest

from agentd.errors import PlanningError
from agentd.model.mission import FuelConfig
from agentd.model.problem import FreeSpace, Problem
from agentd.planning.itinerary import VehicleSituation, Visit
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
