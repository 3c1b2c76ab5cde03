"""Scheduled events: the syntax and its errors, what each event does to a run, and the repaired baselines."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from agentd.model.eci import EventModel
from agentd.model.metrics import instantaneous_eci, observation_times, run_metrics
from agentd.model.problem import FreeSpace, Problem
from sitl.batch import CentralStrategy, DsaStrategy, simulate
from sitl.batch.baselines import GreedyStrategy, TspCycleStrategy
from sitl.batch.errors import ScenarioError
from sitl.batch.event_syntax import load_events, parse_event, parse_events, split_scenario
from sitl.batch.events import PRESETS, TargetsAdded, VehicleLost, When, ZoneAppeared
from sitl.batch.experiment import main
from sitl.batch.scenarios import PAPER_P_E, paper_mission, priority_mission
from sitl.batch.timeline import build_timeline

H = 600


def _run(make, seed: int, events: list[str], horizon: int = H, strategy=TspCycleStrategy):
    problem = Problem(make(seed), FreeSpace())
    timeline = build_timeline(problem, parse_events(events), seed=seed, horizon=horizon)
    s = strategy(problem) if strategy in (TspCycleStrategy, GreedyStrategy, CentralStrategy) else strategy(problem, seed)
    return problem, timeline, s, simulate(problem, s, horizon, timeline=timeline)


# -- syntax -------------------------------------------------------------------------------


@pytest.mark.parametrize("text", ["lost@0.3", "lost@300:2", "join@0.3:5:20,20", "add@0.4:25%", "add@0.4:5",
                                  "remove@0.4:t3,t7", "remove@0.1:10%", "nfz@0.3", "nfz@0.3:0,18 40,18 40,22 0,22",
                                  "threat@0.3:band:2", "pe@0.5:t3=0.001,t4=0.0002", "swap@0.5", "swap@0.5:2"])
def test_every_event_reads_back_from_its_own_spec(text: str) -> None:
    event = parse_event(text)
    assert parse_event(event.spec()) == event


def test_times_are_fractions_or_steps() -> None:
    assert parse_event("lost@0.3").when == When(fraction=0.3) == parse_event("lost@30%").when
    assert parse_event("lost@300").when == When(step=300)
    assert When(fraction=0.3).resolve(1000) == 300 and When(step=12).resolve(1000) == 12
    with pytest.raises(ScenarioError, match="never happens in a run of 100 steps"):
        When(step=100).resolve(100)


@pytest.mark.parametrize("text, message", [
    ("lost", "expected KIND@WHEN"),
    ("boom@0.3", "unknown kind 'boom'"),
    ("lost@1.5", r"fraction of the horizon must be in \[0, 1\)"),
    ("lost@-3", "expected a number|fraction"),
    ("lost@0.3:0", r"MAVLink system id in \[1, 255\]"),
    ("add@0.4", "a number of targets or a share"),
    ("add@0.4:0", "exactly one"),
    ("add@0.4:9000", "number of targets must be in"),
    ("add@0.4:x%", "expected a number"),
    ("pe@0.5:t3", "expected target=value"),
    ("pe@0.5:t3=-1", "P_E of t3 must be in"),
    ("nfz@0.3:0,0 1,1", "3 to 1000 points"),
    ("join@0.3:4:nan,1", "finite"),
])
def test_bad_events_say_what_is_wrong(text: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as e:
        parse_event(text)
    assert text in str(e.value)


def test_event_files_take_mappings_or_strings_and_reject_unknown_fields(tmp_path: Path) -> None:
    good = tmp_path / "events.yaml"
    good.write_text("- {kind: lost, at: 0.3, vehicle: 2}\n- {kind: add, at: '40%', share: 0.25}\n- swap@500\n"
                    "- {kind: nfz, at: 100, polygon: [[0, 18], [40, 18], [40, 22], [0, 22]]}\n"
                    "- {kind: pe, at: 0.5, rates: {t3: 0.001}}\n")
    events = load_events(good)
    assert events[0] == VehicleLost(when=When(fraction=0.3), vehicle=2)
    assert events[1] == TargetsAdded(when=When(fraction=0.4), share=0.25)
    assert events[2].spec() == "swap@500"
    assert isinstance(events[3], ZoneAppeared) and events[3].when == When(step=100)
    as_json = tmp_path / "events.json"
    as_json.write_text(json.dumps([{"kind": "lost", "at": 0.3, "vehicle": 2}]))
    assert load_events(as_json) == events[:1]
    for text, message in [("{kind: lost}", "expected a list"), ("- {kind: lost, at: 0.3, colour: red}",
                          "lost does not take colour"), ("- {kind: fly, at: 0.3}", "unknown kind 'fly'"),
                          ("- {kind: lost, at: true}", "expected a fraction"), ("- [", "invalid YAML")]:
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(ScenarioError, match=message):
            load_events(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_events(tmp_path / "missing.yaml")


def test_presets_are_the_issue_s_four_dynamic_scenarios() -> None:
    assert {"lost", "added", "zone", "swap"} <= set(PRESETS)
    base, events = split_scenario("priority+lost+swap")
    assert base == "priority" and [e.spec() for e in events] == ["lost@0.3", "swap@0.5"]
    with pytest.raises(ScenarioError, match="unknown preset nope"):
        split_scenario("priority+nope")


@pytest.mark.parametrize("events, message", [
    (["lost@0.3:7"], "vehicle 7 is not flying"),
    (["lost@0.1", "lost@0.2", "lost@0.3", "lost@0.4"], "leave no vehicle"),
    (["remove@0.3:t99"], "no target t99"),
    (["remove@0.3:100%"], "would leave none"),
    (["pe@0.3:t1=2"], r"above 1 / step_s"),
    (["join@0.3:2"], "vehicle id 2 is taken"),
    (["join@0.3:9:99,99"], "outside the ROI"),
    (["nfz@0.3:0,0 40,0 40,40 0,40"], "inside the zone or cut off"),
])
def test_events_that_cannot_apply_to_the_mission_are_refused(events: list[str], message: str) -> None:
    problem = Problem(paper_mission(1), FreeSpace())
    with pytest.raises(ScenarioError, match=message):
        build_timeline(problem, parse_events(events), seed=1, horizon=H)


# -- application --------------------------------------------------------------------------


def test_removed_and_added_targets_keep_their_ids_and_remap_indices() -> None:
    problem, tl, _, r = _run(paper_mission, 2, ["remove@0.3:t2,t5", "add@0.5:4"])
    mid, late = tl.revisions[0].problem, tl.revisions[1].problem
    assert "t2" not in mid.ids and mid.n == 18 and mid.index["t3"] == 1  # indices moved, ids did not
    assert late.n == 22 and late.ids[-4:] == ("t21", "t22", "t23", "t24")
    assert tl.ids == (*problem.ids, "t21", "t22", "t23", "t24")
    assert tl.spans[tl.index["t2"]] == (0, 180) and tl.spans[tl.index["t21"]] == (300, None)
    for t, _, k in r.log:  # catalogue indices, only while the target exists
        a, end = tl.spans[k]
        assert a < t and (end is None or t <= end)
    # observations land on the right target's position (index remapping of committed visits)
    for t, vid, k in r.log:
        assert math.dist(r.trajectories[t - 1, r.vehicles.index(vid)], tl.positions[k]) < 1e-6
    assert any(k == tl.index["t3"] and t > 180 for t, _, k in r.log)


def test_an_added_target_counts_from_its_activation_and_a_removed_one_stops_counting() -> None:
    models = (EventModel(starts=(0,), p=(1e-3,), linear=False, c=1.0),) * 2
    spans = ((0, 50), (40, None))
    eci = instantaneous_eci(models, [(60, 1)], 100, spans)
    assert eci[39] == pytest.approx(1e-3 * 39)  # target 1 does not exist yet
    assert eci[45] == pytest.approx(1e-3 * 45 + 1e-3 * 5)  # fresh at 40
    assert eci[50] == pytest.approx(1e-3 * 10)  # target 0 gone at its removal
    assert eci[70] == pytest.approx(1e-3 * 10)
    m = run_metrics(models, 0.8, [(60, 1)], 100, spans)
    assert m.idle_worst == 50  # t0's only gap [0, 50]; t1's gaps [40, 60] and [60, 100]
    assert m.t_exp == 20  # t1 waited 20 steps for its first observation; t0 never observed, then removed
    assert m.eci_mean == pytest.approx(float(np.mean(eci[1:])))


def test_a_lost_vehicle_stops_and_the_others_take_over_its_targets() -> None:
    problem, tl, _, r = _run(paper_mission, 3, ["lost@0.3"], strategy=DsaStrategy)
    i = r.vehicles.index(4)
    assert np.isnan(r.trajectories[180:, i]).all() and not np.isnan(r.trajectories[:180, i]).any()
    assert all(t <= 180 for t, vid, _ in r.log if vid == 4) and any(vid == 4 for _, vid, _ in r.log)
    assert all(any(t > 300 for t, _, k2 in r.log if k2 == k) for k in range(problem.n))


def test_a_joining_vehicle_starts_at_its_home_and_flies() -> None:
    _, tl, _, r = _run(paper_mission, 3, ["join@0.3:7:5,5"], strategy=GreedyStrategy)
    i = r.vehicles.index(7)
    assert np.isnan(r.trajectories[:180, i]).all() and tuple(r.trajectories[180, i]) == (5.0, 5.0)
    assert any(vid == 7 for _, vid, _ in r.log)


def test_a_zone_reroutes_everyone_around_it_and_lengthens_the_cycle() -> None:
    problem, tl, cycle, r = _run(paper_mission, 4, ["nfz@0.3"])
    geometry = tl.revisions[0].problem.geometry
    assert len(tl.revisions[0].problem.mission.no_fly_zones) == 2  # the band and its gap
    for t in range(185, H):  # after the few steps out of the band, nobody is ever inside it
        for p in r.trajectories[t]:
            assert geometry.is_free(p)
    before = TspCycleStrategy(problem).cycle_steps
    assert cycle.cycle_steps > before  # the band cuts the tour
    assert all(any(t > 250 for t, _, k2 in r.log if k2 == k) for k in range(problem.n))


def test_swapped_priorities_change_the_true_event_model_and_the_plan() -> None:
    problem, tl, _, r = _run(priority_mission, 5, ["swap@0.5"], strategy=GreedyStrategy)
    high = [k for k, m in enumerate(problem.utility.models) if m.p[0] > PAPER_P_E * 1.5]
    new = tl.revisions[0].problem
    raised = [k for k, m in enumerate(new.utility.models) if m.p[0] > PAPER_P_E * 1.5]
    assert len(high) == len(raised) == 3 and not set(high) & set(raised)
    for k in high:
        assert tl.models[k].starts == (0, 300) and tl.models[k].p == pytest.approx((1e-3, 1e-4))
    # the metric integrates the true piecewise rate: an unobserved target after the swap accrues at 1e-4
    m = tl.models[high[0]]
    assert m.gap_eci(250, 350) == pytest.approx(50 * 1e-3 + 50 * 1e-4)


def test_a_swap_reverses_graded_priorities_and_raises_a_few_when_all_are_alike() -> None:
    problem = Problem(paper_mission(8), FreeSpace())
    tl = build_timeline(problem, parse_events(["pe@0.2:t1=0.001,t2=0.0005", "swap@0.5"]), seed=8, horizon=H)
    before = {t.id: t.p_e.values[0] for t in tl.revisions[0].problem.mission.targets}
    after = {t.id: t.p_e.values[0] for t in tl.revisions[1].problem.mission.targets}
    assert sorted(before.values()) == sorted(after.values())  # the same values, the ranking reversed
    assert after["t1"] == after["t2"] == PAPER_P_E
    assert sorted(k for k, v in after.items() if v > PAPER_P_E) != ["t1", "t2"]
    top = max(after, key=after.get)
    assert after[top] == 0.001 and tl.models[tl.index[top]].p == pytest.approx((1e-4, 1e-3))
    alike = build_timeline(problem, parse_events(["swap@0.5:4"]), seed=8, horizon=H).revisions[0].problem
    assert sorted(t.p_e.values[0] for t in alike.mission.targets)[-5:] == [PAPER_P_E] + [10 * PAPER_P_E] * 4
    with pytest.raises(ScenarioError, match="count only applies"):
        build_timeline(Problem(priority_mission(8), FreeSpace()), parse_events(["swap@0.5:2"]), seed=8, horizon=H)


def test_the_cycle_respaces_the_survivors_evenly_after_a_loss() -> None:
    horizon = 1500
    problem, tl, cycle, r = _run(paper_mission, 0, ["lost@0.2"], horizon=horizon)
    assert len(problem.homes) == 4
    times = observation_times(r.observations(), problem.n, horizon)
    gaps = [b - a for ts in times for a, b in zip(ts, ts[1:]) if a >= 700]
    period = cycle.cycle_steps / 3
    assert gaps and max(gaps) <= 1.15 * period and min(gaps) >= 0.85 * period
    assert abs(np.mean(gaps) - period) < 0.05 * period


@pytest.mark.parametrize("strategy", [DsaStrategy, CentralStrategy, TspCycleStrategy, GreedyStrategy])
def test_same_seed_same_run_with_events(strategy) -> None:
    events = ["lost@0.3", "add@0.4:25%", "nfz@0.3", "swap@0.5"]
    runs = [_run(priority_mission, 6, events, horizon=400, strategy=strategy)[3] for _ in range(2)]
    assert runs[0].log == runs[1].log
    assert np.array_equal(runs[0].trajectories, runs[1].trajectories, equal_nan=True)
    other = _run(priority_mission, 7, events, horizon=400, strategy=strategy)[3]
    assert other.log != runs[0].log


# -- the experiment -----------------------------------------------------------------------


def test_experiment_reports_several_scenarios_in_one_table(tmp_path: Path, capsys) -> None:
    args = ["paper-5.3", "priority+lost", "--events", "swap@0.5", "--runs", "2", "--horizon", "200",
            "--workers", "1", "--strategies", "tsp-cycle,greedy", "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "paper-5.3 swap@0.5" in out and "priority+lost swap@0.5" in out and "ECI / cycle" in out
    data = json.loads((tmp_path / "results.json").read_text())
    entries = data["scenarios"]
    assert [e["config"]["label"] for e in entries] == ["paper-5.3 swap@0.5", "priority+lost swap@0.5"]
    assert entries[1]["config"]["schedule"] == ["lost@0.3", "swap@0.5"]
    assert all(set(e["strategies"]) == {"tsp-cycle", "greedy"} for e in entries)


def test_one_dynamic_scenario_keeps_the_single_table_without_the_paper_rows(tmp_path: Path, capsys) -> None:
    assert main(["paper-5.3", "--events", "lost@0.3", "--runs", "1", "--horizon", "150", "--workers", "1",
                 "--no-plots", "--strategies", "tsp-cycle", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "scenario paper-5.3 lost@0.3:" in out and "paper centralized" not in out
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["config"]["events"] == ["lost@0.3"] and data["runs"][0]["metrics"]["tsp-cycle"]["t_exp"] > 0


def test_a_strategy_without_reconfigure_is_refused_when_events_are_scheduled() -> None:
    class Frozen:
        name = "frozen"

        def decide(self, now, situations, previous, last_obs):
            return {}

    problem = Problem(paper_mission(0), FreeSpace())
    timeline = build_timeline(problem, parse_events(["lost@0.5"]), seed=0, horizon=50)
    with pytest.raises(TypeError, match="no reconfigure"):
        simulate(problem, Frozen(), 50, timeline=timeline)


@pytest.mark.parametrize("bad, message", [(["--events", "lost@2.0"], "fraction"),
                                          (["--events", "lost@0.3:9"], "vehicle 9 is not flying"),
                                          (["--events-file", "/nonexistent.yaml"], "cannot read"),
                                          (["clustered", "--horizon-sweep", "100,200"], "one scenario")])
def test_experiment_refuses_bad_events_with_exit_2_and_writes_nothing(bad, message, tmp_path: Path, capsys) -> None:
    assert main(["priority", *bad, "--runs", "1", "--out", str(tmp_path / "out")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_dynamic_experiment_numbers_do_not_depend_on_the_worker_count(tmp_path: Path) -> None:
    common = ["priority+zone", "--events", "lost@0.5", "--runs", "2", "--horizon", "150", "--no-plots",
              "--strategies", "decentralized,tsp-cycle"]
    assert main([*common, "--workers", "1", "--out", str(tmp_path / "a")]) == 0
    assert main([*common, "--workers", "2", "--out", str(tmp_path / "b")]) == 0
    a, b = (json.loads((tmp_path / d / "results.json").read_text()) for d in "ab")
    assert [r["metrics"] for r in a["runs"]] == [r["metrics"] for r in b["runs"]]
