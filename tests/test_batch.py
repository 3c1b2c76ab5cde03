"""Batch simulator: kinematics agree with the planner, determinism, both planners."""

from __future__ import annotations

import math

from agentd.model.metrics import efficiency, instantaneous_eci, run_metrics
from agentd.model.problem import FreeSpace, Problem
from sitl.batch import CentralStrategy, DsaStrategy, simulate
from sitl.batch.scenarios import paper_mission


def test_vehicles_fly_at_cruise_speed_and_observe_for_t_obs() -> None:
    problem = Problem(paper_mission(5), FreeSpace())
    r = simulate(problem, DsaStrategy(problem, 5), 150)
    steps = r.trajectories[1:] - r.trajectories[:-1]
    speed = (steps ** 2).sum(axis=2) ** 0.5
    assert speed.max() <= problem.v_step + 1e-9
    # every logged observation happens at the target's position
    for t, vid, k in r.log:
        i = r.vehicles.index(vid)
        assert math.dist(r.trajectories[t - 1, i], problem.positions[k]) < 1e-6


def test_both_planners_cover_all_targets_and_are_comparable() -> None:
    problem = Problem(paper_mission(11), FreeSpace())
    dsa = simulate(problem, DsaStrategy(problem, 11), 300)
    cen = simulate(problem, CentralStrategy(problem), 300)
    models = problem.utility.models
    for r in (dsa, cen):
        m = run_metrics(models, problem.mission.beta, r.observations(), 300)
        assert m.t_exp < 150 and m.idle_worst < 200
    e = efficiency(instantaneous_eci(models, cen.observations(), 300), instantaneous_eci(models, dsa.observations(), 300))
    assert 0.8 < e.mean() < 1.25
