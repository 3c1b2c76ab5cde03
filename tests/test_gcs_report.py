"""gcs report: merging hand-made observation logs, the metrics over a window, the files it writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agentd.model.eci import EventModel
from agentd.model.template import load_mission
from agentd.wire import Observation
from gcs import commands
from gcs.logs import merge, read_observations
from gcs.report import build_report, choose_window, shifted_model

MISSION = """\
name: tiny
origin: {lat: 0, lon: 0}
roi: [[0, 0], [100, 0], [100, 100], [0, 100]]
targets:
  - {id: a, position: [20, 20], p_e: 0.01}
  - {id: b, position: [80, 80], p_e: 0.01}
no_fly_zones:
  - {id: wall, polygon: [[45, 30], [55, 30], [55, 70], [45, 70]]}
threats:
  - {id: smoke, polygon: [[60, 10], [90, 10], [90, 40], [60, 40]], penalty: 0.1}
vehicles:
  - {id: 1, home: [5, 5]}
  - {id: 2, home: [10, 5]}
v0: 10
"""


def line(vehicle: int, target: str, t: float, seq: int) -> str:
    return json.dumps({"vehicle": vehicle, "target": target, "t": t, "seq": seq}) + "\n"


@pytest.fixture
def flown(tmp_path: Path) -> tuple[Path, list[Path]]:
    """Two vehicles' state dirs; each logged both vehicles' observations, plus damage and an unknown target."""
    mission = tmp_path / "tiny.yaml"
    mission.write_text(MISSION)
    v1, v2 = tmp_path / "vehicle-1", tmp_path / "vehicle-2"
    v1.mkdir()
    v2.mkdir()
    (v1 / "observations.jsonl").write_text(
        line(1, "a", 102.0, 0) + "{not json\n" + line(2, "b", 104.0, 1) + line(1, "zz", 105.0, 2))
    (v2 / "observations.jsonl").write_text(
        line(1, "a", 102.0, 0) + line(2, "b", 104.0, 0) + line(1, "a", 106.0, 1) + '{"vehicle": 2, "tar')
    return mission, [v1, v2]


def test_logs_are_read_without_the_lock_and_merged_without_duplicates(flown):
    _, (v1, v2) = flown
    r1, r2 = read_observations(v1), read_observations(v2)
    assert (len(r1.observations), r1.corrupt, r1.in_progress) == (3, 1, False)
    assert (len(r2.observations), r2.corrupt, r2.in_progress) == (3, 0, True)  # a torn append is not corruption
    merged, dups = merge([*r1.observations, *r2.observations])
    assert dups == 2
    assert [(o.vehicle, o.target, o.t) for o in merged] == [(1, "a", 102.0), (2, "b", 104.0), (1, "zz", 105.0),
                                                            (1, "a", 106.0)]


def test_metrics_over_an_explicit_window_match_a_hand_computation(flown):
    mission_path, dirs = flown
    mission = load_mission(mission_path)
    reads = [read_observations(d) for d in dirs]
    merged, dups = merge(o for r in reads for o in r.observations)
    window = choose_window(mission, merged, 100.0, 110.0)
    report = build_report(mission, merged, window, reads, dups)
    m = report.metrics
    # steps since 100 s: a observed at 2 and 6, b at 4; horizon 10
    idle_a = np.array([1, 0, 1, 2, 3, 0, 1, 2, 3, 4])
    idle_b = np.array([1, 2, 3, 0, 1, 2, 3, 4, 5, 6])
    assert (m.horizon, m.t_exp, m.idle_worst, m.observations) == (10, 4.0, 6, 3)
    assert m.eci_worst == pytest.approx(0.01 * 6)
    assert m.eci_mean == pytest.approx(0.01 * (idle_a + idle_b).sum() / 10)
    utilities = [np.mean(0.8 ** (0.01 * idle_a)), np.mean(0.8 ** (0.01 * idle_b))]
    assert m.utility_mean == pytest.approx(np.mean(utilities))
    assert m.utility_worst == pytest.approx(min(utilities))
    assert report.unknown_targets == {"zz": 1}
    rows = {r["id"]: r for r in report.target_rows()}
    assert rows["a"] == {"id": "a", "observations": 2, "first_s": 102.0, "last_s": 106.0, "worst_gap_s": 4.0}
    assert rows["b"]["worst_gap_s"] == 6.0
    assert report.sequences == {1: ((102.0, "a"), (106.0, "a")), 2: ((104.0, "b"),)}


def test_the_default_window_hugs_the_observations(flown):
    mission_path, dirs = flown
    mission = load_mission(mission_path)
    merged, _ = merge(o for d in dirs for o in read_observations(d).observations)
    window = choose_window(mission, merged)
    assert (window.start_s, window.end_s, window.steps) == (101.0, 106.0, 5)  # one t_obs before the first
    m = build_report(mission, merged, window).metrics
    assert (m.t_exp, m.idle_worst) == (3.0, 4.0)  # a at steps 1 and 5, b at 3


def test_windows_snap_to_steps_and_refuse_to_run_backwards(flown):
    mission = load_mission(flown[0])
    obs = [Observation(vehicle=1, target="a", t=10.0, seq=0)]
    w = choose_window(mission, obs, 3.4, 7.2)
    assert (w.start_s, w.end_s) == (3.0, 8.0)
    with pytest.raises(Exception, match="--end: expected an end at least one step"):
        choose_window(mission, obs, 9.0, 8.5)


def test_a_piecewise_rate_keeps_its_mission_time_schedule_in_a_late_window():
    m = EventModel(starts=(0, 300), p=(1e-3, 4e-3), linear=False, c=1.0)
    assert shifted_model(m, 100) == EventModel(starts=(0, 200), p=(1e-3, 4e-3), linear=False, c=1.0)
    assert shifted_model(m, 400).stationary and shifted_model(m, 400).p == (4e-3,)
    for a, b in ((0, 50), (150, 250), (180, 420)):
        assert shifted_model(m, 100).gap_eci(a, b) == pytest.approx(m.gap_eci(a + 100, b + 100))


def test_report_command_writes_json_markdown_and_readable_figures(flown, tmp_path, capsys):
    mission_path, (v1, v2) = flown
    out = tmp_path / "out"
    rc = commands.main(["report", "--mission", str(mission_path), "--state-dir", str(v1), "--state-dir", str(v2),
                        "--out", str(out), "--start", "100", "--end", "110",
                        "--add-nfz", "crane", "30,60 40,60 40,70", "--add-threat", "fire", "70,60 80,60 80,70", "0.5"])
    assert rc == 0
    stdout, stderr = capsys.readouterr()
    assert "t_exp 4 s, idle_worst 6 s" in stdout and "1 corrupt log lines skipped" in stderr
    doc = json.loads((out / "report.json").read_text())
    assert doc["metrics"]["t_exp"] == 4 and doc["metrics"]["idle_worst_s"] == 6.0
    assert doc["window"] == {"start_s": 100.0, "end_s": 110.0, "step_s": 1.0, "steps": 10}
    assert doc["duplicates_removed"] == 2 and doc["unknown_targets"] == {"zz": 1}
    assert doc["zones_added_in_flight"] == ["crane", "fire"]
    md = (out / "report.md").read_text()
    assert "| idle_worst (longest gap of any target) | 6 steps (6 s) |" in md and "| a | 2 | 102 | 106 | 4 |" in md
    for name in ("map.png", "idleness.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_report_input_errors_exit_2_and_an_empty_report_exits_1(flown, tmp_path, capsys):
    mission_path, (v1, _) = flown
    base = ["report", "--mission", str(mission_path), "--out", str(tmp_path / "o")]
    assert commands.main([*base, "--state-dir", str(tmp_path / "nowhere")]) == 2
    assert "--state-dir:" in capsys.readouterr().err
    empty = tmp_path / "vehicle-9"
    empty.mkdir()
    assert commands.main([*base, "--state-dir", str(empty)]) == 1
    err = capsys.readouterr().err
    assert "has no observation log" in err and "no observations to report on" in err
    assert commands.main([*base, "--state-dir", str(v1), "--start", "50", "--end", "40"]) == 2
    assert commands.main([*base, "--state-dir", str(v1), "--add-nfz", "wall", "1,1 2,1 2,2"]) == 2
    assert "--add-nfz: zone id 'wall' is already used" in capsys.readouterr().err
    assert commands.main([*base, "--state-dir", str(v1), "--add-threat", "t", "1,1 2,1 2,2", "high"]) == 2
