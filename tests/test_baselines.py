"""Baseline strategies: a good tour, itineraries the simulator flies as planned, sane idleness."""

from __future__ import annotations

import itertools
import math
import random
from typing import Mapping, Sequence

import numpy as np
import pytest

from agentd.model.metrics import instantaneous_eci, observation_times, run_metrics
from agentd.model.problem import FreeSpace, Problem
from agentd.planning.itinerary import Itinerary, VehicleSituation
from sitl.batch import simulate
from sitl.batch.baselines import GreedyStrategy, TspCycleStrategy, good_tour, tour_length
from sitl.batch.scenarios import paper_mission


class Recorder:
    """Wraps a strategy and keeps every new committed head it hands out, with its predicted timing."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.name = inner.name
        self.stats = inner.stats
        self.heads: list[tuple[int, int, int, int]] = []  # (vehicle, target, arrive, done)
        self.decisions: list[tuple[int, dict[int, VehicleSituation], dict[int, Itinerary]]] = []

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]:
        out = self.inner.decide(now, situations, previous, last_obs)
        self.decisions.append((now, dict(situations), out))
        for vid, it in out.items():
            if situations[vid].committed is None and it.committed:
                self.heads.append((vid, it.visits[0].target, it.visits[0].arrive, it.visits[0].done))
        return out


def _dist(points: list[tuple[float, float]]) -> list[list[float]]:
    return [[math.dist(a, b) for b in points] for a in points]


@pytest.mark.parametrize("seed", range(4))
def test_good_tour_matches_brute_force_on_small_instances(seed: int) -> None:
    rng = random.Random(seed)
    pts = [(rng.uniform(0, 40), rng.uniform(0, 40)) for _ in range(8)]
    d = _dist(pts)
    tour = good_tour(d)
    assert sorted(tour) == list(range(8)) and tour[0] == 0
    optimum = min(tour_length(d, (0, *p)) for p in itertools.permutations(range(1, 8)))
    assert tour_length(d, tour) <= optimum * 1.01


def test_good_tour_is_deterministic_and_2opt_optimal() -> None:
    problem = Problem(paper_mission(3), FreeSpace())
    d = problem.leg_m
    tour = good_tour(d)
    assert tour == good_tour(d)
    n = len(tour)
    for i in range(n):
        for j in range(i + 2, n):
            a, b, c, e = tour[i], tour[i + 1], tour[j], tour[(j + 1) % n]
            if e == a:
                continue
            assert d[a][c] + d[b][e] >= d[a][b] + d[c][e] - 1e-9


@pytest.mark.parametrize("make", [TspCycleStrategy, GreedyStrategy])
def test_itineraries_are_flown_exactly_as_timed(make) -> None:
    problem = Problem(paper_mission(7), FreeSpace())
    rec = Recorder(make(problem))
    result = simulate(problem, rec, 300)
    assert rec.name in ("tsp-cycle", "greedy") and rec.stats.epochs == len(rec.decisions)
    for now, situations, out in rec.decisions:
        assert set(out) == set(situations)
        for vid, it in out.items():
            assert it.vehicle == vid and it.committed and it.visits
            for v in it.visits:
                assert v.done == v.arrive + problem.t_obs and v.arrive >= now
            for a, b in zip(it.visits, it.visits[1:]):
                assert b.arrive == a.done + problem.leg_steps[a.target][b.target]
        heads = [it.committed_target for it in out.values()]
        assert len(heads) == len(set(heads)), "two vehicles committed to one target"
    # every observation the simulator logged is one of the heads, completed exactly when predicted
    predicted = sorted((done, vid, k) for vid, k, _, done in rec.heads if done <= 300)
    assert sorted(result.log) == predicted


def test_tsp_vehicles_start_on_distinct_targets_and_cycle_the_tour() -> None:
    problem = Problem(paper_mission(2), FreeSpace())
    s = TspCycleStrategy(problem)
    assert sorted(s.tour) == list(range(problem.n))
    assert len(set(s.starts.values())) == len(problem.homes)
    result = simulate(problem, s, 400)
    for vid in result.vehicles:
        seq = [k for _, v, k in sorted(result.log) if v == vid]
        start = s.tour.index(seq[0])
        assert seq == [s.tour[(start + i) % problem.n] for i in range(len(seq))]


@pytest.mark.parametrize("seed", [0, 1, 4])
def test_tsp_cycle_steady_state_is_near_the_design_figure(seed: int) -> None:
    """An evenly spaced cyclic patrol: ≈ 21.5 steps mean idleness, mean ECI ≈ 0.043 on a 152-step tour (docs/MODEL.md).

    Our legs take whole steps, so the cycle is ≈ 10 steps longer than the
    continuous one: the band allows for it and for the instance's own tour.
    """
    problem = Problem(paper_mission(seed), FreeSpace())
    s = TspCycleStrategy(problem)
    horizon, n_vehicles = 800, len(problem.homes)
    result = simulate(problem, s, horizon)
    eci = instantaneous_eci(problem.utility.models, result.observations(), horizon)
    idle = eci[200:] / (1e-4 * problem.n)  # unit cost, P_E 1e-4: ECI = P_E x summed idleness
    assert 18.0 < idle.mean() < 27.0
    assert 0.036 < eci[200:].mean() < 0.054
    # evenly spaced: every steady-state revisit gap is close to cycle / N
    times = observation_times(result.observations(), problem.n, horizon)
    gaps = [b - a for ts in times for a, b in zip(ts, ts[1:]) if a >= 200]
    assert max(gaps) <= 1.25 * s.cycle_steps / n_vehicles
    assert abs(idle.mean() - (s.cycle_steps / n_vehicles - 1) / 2) < 2.5


def test_greedy_covers_everything_but_trails_the_tour() -> None:
    problem = Problem(paper_mission(5), FreeSpace())
    models, beta = problem.utility.models, problem.mission.beta
    greedy = run_metrics(models, beta, simulate(problem, GreedyStrategy(problem), 600).observations(), 600)
    tsp = run_metrics(models, beta, simulate(problem, TspCycleStrategy(problem), 600).observations(), 600)
    assert math.isfinite(greedy.t_exp) and greedy.t_exp < 150
    assert tsp.eci_mean < greedy.eci_mean < 0.1
    assert np.isfinite(tsp.t_exp) and tsp.idle_worst < greedy.idle_worst
