"""Named scenarios: deterministic from the seed, the layouts they promise, selectable in ``sitl experiment``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from agentd.model.problem import FreeSpace, Problem
from sitl.batch.baselines import TspCycleStrategy
from sitl.batch.experiment import SCENARIOS, main
from sitl.batch.scenarios import CLUSTER_SIDE, PAPER_P_E, clustered_mission, paper_mission, priority_mission


@pytest.mark.parametrize("make", [paper_mission, priority_mission, clustered_mission])
def test_same_seed_same_mission_other_seed_other_layout(make) -> None:
    assert make(7) == make(7)
    assert [t.position for t in make(7).targets] != [t.position for t in make(8).targets]


def test_priority_is_the_paper_layout_with_three_targets_ten_times_as_likely() -> None:
    highs = []
    for seed in range(6):
        paper, prio = paper_mission(seed), priority_mission(seed)
        assert [t.position for t in prio.targets] == [t.position for t in paper.targets]
        assert prio.vehicles == paper.vehicles
        rates = [t.p_e.values[0] for t in prio.targets]
        high = [k for k, r in enumerate(rates) if r > PAPER_P_E]
        assert len(high) == 3 and all(math.isclose(rates[k], 10 * PAPER_P_E) for k in high)
        assert all(r == PAPER_P_E for k, r in enumerate(rates) if k not in high)
        highs.append(tuple(high))
    assert len(set(highs)) > 1  # the seed chooses which ones


def test_clustered_has_four_far_apart_tight_clusters_and_a_long_loop() -> None:
    m = clustered_mission(3)
    assert len(m.targets) == 20 and len(m.vehicles) == 4
    pts = [t.position for t in m.targets]
    clusters = [pts[i:i + 5] for i in range(0, 20, 5)]
    for c in clusters:
        assert max(math.dist(a, b) for a in c for b in c) <= 12.0
    for i, a in enumerate(clusters):
        for b in clusters[i + 1:]:
            assert min(math.dist(p, q) for p in a for q in b) >= 50.0
    assert all(0 <= x <= CLUSTER_SIDE and 0 <= y <= CLUSTER_SIDE for x, y in pts)
    # every cluster is within the 60-step window from the common start
    home = m.vehicles[0].home
    assert all(math.dist(home, p) < 60 for p in pts)
    cycle = TspCycleStrategy(Problem(m, FreeSpace())).cycle_steps
    assert cycle > 4 * 70  # one loop has to fly every inter-cluster leg


def test_new_scenarios_are_selectable_in_the_experiment(tmp_path: Path, capsys) -> None:
    assert {"paper-5.3", "priority", "clustered"} <= set(SCENARIOS)
    for name in ("priority", "clustered"):
        out = tmp_path / name
        assert main([name, "--runs", "1", "--horizon", "120", "--workers", "1", "--no-plots",
                     "--strategies", "tsp-cycle,greedy", "--out", str(out)]) == 0
        data = json.loads((out / "results.json").read_text())
        assert data["config"]["scenario"] == name
        assert "paper centralized" not in capsys.readouterr().out
