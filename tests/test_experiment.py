"""``sitl experiment``: end to end, exit codes, determinism, the summary maths and the progress bar."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import pytest

from sitl.batch.experiment import main
from sitl.batch.progress import Progress
from sitl.batch.summary import describe, t975
from sitl.cli import main as sitl_main

SMALL = ["--runs", "3", "--horizon", "200", "--workers", "1"]


def _numbers(data: dict) -> dict:
    """Everything in the results that must not depend on timing."""
    runs = [{k: v for k, v in r.items() if k != "sim_seconds"} for r in data["runs"]]
    strategies = {n: {k: v for k, v in s.items() if k != "sim_seconds_per_run"} for n, s in data["strategies"].items()}
    return {"config": data["config"], "strategies": strategies, "efficiency": data["efficiency"], "runs": runs}


def test_end_to_end_writes_the_table_json_and_plots(tmp_path: Path, capsys) -> None:
    out = tmp_path / "exp"
    extra = tmp_path / "copy.json"
    assert sitl_main(["experiment", "paper-5.3", *SMALL, "--out", str(out), "--json", str(extra)]) == 0
    captured = capsys.readouterr()
    for row in ("decentralized", "centralized", "tsp-cycle", "greedy", "paper centralized", "paper decentralized"):
        assert row in captured.out
    assert "E_neg" in captured.out and "0.9896" in captured.out
    assert "3/3" in captured.err  # the progress bar went to stderr
    data = json.loads((out / "results.json").read_text())
    assert json.loads(extra.read_text()) == data
    assert set(data) >= {"config", "paper", "strategies", "efficiency", "runs", "timing", "ci"}
    assert data["config"]["runs"] == 3 and data["config"]["horizon"] == 200
    assert list(data["strategies"]) == ["patrol", "decentralized", "centralized", "tsp-cycle", "greedy"]
    for s in data["strategies"].values():
        for m in ("t_exp", "idle_worst", "eci_mean", "eci_worst", "utility_mean", "utility_worst"):
            assert s[m]["n"] == 3 and s[m]["mean"] is not None and s[m]["ci95"] >= 0
    assert data["paper"]["table_5_1"]["centralized"]["idle_worst"] == 138
    assert len(data["runs"]) == 3 and [r["seed"] for r in data["runs"]] == [0, 1, 2]
    eff = data["efficiency"]
    assert eff["steps"] == sum(r["efficiency"]["steps"] for r in data["runs"])
    assert eff["min"] == min(r["efficiency"]["min"] for r in data["runs"]) and eff["min"] <= eff["mean"]
    # ECI_worst is P_E x idle_worst with the paper's unit cost, run by run
    for r in data["runs"]:
        for m in r["metrics"].values():
            assert math.isclose(m["eci_worst"], 1e-4 * m["idle_worst"])
    for name in ("metrics_vs_paper.png", "trajectories.png", "idleness.png"):
        png = out / name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_unknown_scenario_exits_2_and_lists_the_known_ones(tmp_path: Path, capsys) -> None:
    assert main(["paper-9.9", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "paper-9.9" in err and "paper-5.3" in err
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("bad", [["--runs", "0"], ["--strategies", "decentralized,bogus"],
                                 ["--horizon-sweep", "100,x"], ["--epoch", "sometimes"], ["--rank", "best"]])
def test_bad_options_exit_2(bad: list[str], tmp_path: Path, capsys) -> None:
    assert main(["paper-5.3", *bad, "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip()


def test_same_seed_same_numbers_whatever_the_worker_count(tmp_path: Path) -> None:
    common = ["paper-5.3", "--runs", "3", "--horizon", "150", "--seed", "40", "--no-plots"]
    assert main([*common, "--workers", "1", "--out", str(tmp_path / "a")]) == 0
    assert main([*common, "--workers", "1", "--out", str(tmp_path / "b")]) == 0
    assert main([*common, "--workers", "2", "--out", str(tmp_path / "c")]) == 0
    a, b, c = (json.loads((tmp_path / d / "results.json").read_text()) for d in "abc")
    assert _numbers(a) == _numbers(b) == _numbers(c)
    assert [r["seed"] for r in a["runs"]] == [40, 41, 42]
    assert not (tmp_path / "a" / "trajectories.png").exists()


def test_rank_overrides_the_scenario_and_changes_the_decentralized_numbers(tmp_path: Path, capsys) -> None:
    from agentd.model.mission import Rank
    from sitl.batch.experiment import scenario_problem

    mission = str(Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml")
    assert scenario_problem(mission, 0)[1].rank is Rank.RATE  # the shipped example asks for it
    assert scenario_problem(mission, 0, "total")[1].rank is Rank.TOTAL
    assert scenario_problem("paper-5.3", 0)[1].rank is Rank.TOTAL
    common = ["paper-5.3", "--runs", "2", "--horizon", "200", "--workers", "1", "--no-plots",
              "--strategies", "decentralized"]
    assert main([*common, "--out", str(tmp_path / "total")]) == 0
    assert main([*common, "--rank", "rate", "--out", str(tmp_path / "rate")]) == 0
    assert "rank=rate" in capsys.readouterr().out
    total, rate = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("total", "rate"))
    assert rate["config"]["rank"] == "rate" and total["config"]["rank"] is None
    assert _numbers(total) != _numbers(rate)


def test_horizon_sweep_repeats_the_summary(tmp_path: Path, capsys) -> None:
    args = ["paper-5.3", "--runs", "2", "--workers", "1", "--horizon-sweep", "100,250",
            "--strategies", "decentralized,centralized,tsp-cycle", "--out", str(tmp_path)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "horizon sweep" in out and "250" in out
    data = json.loads((tmp_path / "results.json").read_text())
    assert [e["config"]["horizon"] for e in data["sweep"]] == [100, 250]
    assert all(set(e["strategies"]) == {"decentralized", "centralized", "tsp-cycle"} for e in data["sweep"])
    assert all(e["efficiency"]["runs"] == 2 for e in data["sweep"])


def test_student_t_interval() -> None:
    assert t975(1) == 12.706 and t975(30) == 2.042
    assert abs(t975(60) - 2.000) < 1e-3 and abs(t975(149) - 1.976) < 1e-3 and abs(t975(10**6) - 1.95996) < 1e-4
    d = describe([1.0, 2.0, 3.0, None, math.inf])
    assert d["n"] == 3 and d["mean"] == 2.0 and d["std"] == 1.0
    assert math.isclose(d["ci95"], 4.303 / math.sqrt(3))
    assert describe([5.0])["ci95"] is None and describe([])["mean"] is None


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_progress_bar_redraws_on_a_tty_and_prints_deciles_elsewhere() -> None:
    clock = FakeClock()
    pipe = io.StringIO()
    bar = Progress(150, stream=pipe, clock=clock, tty=False)
    for _ in range(150):
        clock.t += 0.5
        bar.advance()
    bar.close()
    lines = pipe.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in pipe.getvalue()
    assert lines[0].startswith("runs [") and "15/150" in lines[0] and "eta 1:08" in lines[0]
    assert "150/150" in lines[-1] and "elapsed 1:15" in lines[-1]
    term = io.StringIO()
    bar = Progress(3, stream=term, clock=clock, tty=True)
    for _ in range(3):
        bar.advance()
    bar.close()
    assert term.getvalue().count("\r") == 3 and term.getvalue().endswith("3/3 100% elapsed 0:00 eta 0:00\n")
