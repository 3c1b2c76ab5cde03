"""bench/run_all.py: the quick and full profiles, the streamed run with its heartbeat, the JSON stamp, the budget.

The benches themselves are not run here (that is `make bench`); fake benches in a
temporary bench/ folder stand in for them where the runner's behaviour is tested.
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
import textwrap
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}_under_test", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


run_all = _load("run_all")
summary = _load("summary")


def test_every_bench_has_a_quick_form_and_the_table_names_no_other() -> None:
    # a bench without one would run at full size in `make bench` and break the 10-minute budget
    assert set(run_all.QUICK) == set(run_all.discover())


def test_every_quick_option_is_one_its_bench_declares() -> None:
    for name, path in run_all.discover().items():
        source = path.read_text()
        for opt in (a for a in run_all.QUICK[name].args if a.startswith("--")):
            assert re.search(rf"add_argument\(\s*\"{re.escape(opt)}\"", source), f"{name}: no option {opt}"
        for opt in (a for a in run_all.FULL_ARGS.get(name, ()) if a.startswith("--")):
            assert re.search(rf"add_argument\(\s*\"{re.escape(opt)}\"", source), f"{name}: no option {opt}"


def _opts(args: tuple[str, ...]) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for i, a in enumerate(args):
        if a.startswith("--"):
            nxt = args[i + 1] if i + 1 < len(args) else None
            out[a] = nxt if nxt is not None and not nxt.startswith("--") else None
    return out


def test_the_quick_profile_keeps_the_figures_the_issue_defines_by_their_size() -> None:
    exp = _opts(run_all.QUICK["experiment"].args)
    assert not {"--runs", "--horizon", "--workers"} & set(exp)  # 150 runs x 1000 steps, 2 workers: the defaults
    assert run_all.QUICK["experiment"].smaller == ""
    scale = _opts(run_all.QUICK["scale"].args)
    assert "--full-baseline" in scale and not {"--horizon", "--strategies"} & set(scale)
    # the rows read these sizes: a quick --sizes / --missions must keep them (absent: the bench's default has them)
    for name, opt, needed in (("negotiation", "--sizes", {"4", "16"}), ("planning_curve", "--sizes", {"200"}),
                              ("memory", "--missions", {"example", "fleet16-200"})):
        given = _opts(run_all.QUICK[name].args).get(opt)
        assert given is None or needed <= set(given.split(",")), f"{name} {opt} {given} drops {needed}"


def test_a_quick_form_that_shortens_a_measurement_says_what_it_shortened() -> None:
    for name, q in run_all.QUICK.items():
        shortened = {"--seconds", "--trials", "--seeds", "--calls", "--runs", "--sizes", "--n", "--rounds",
                     "--epochs", "--messages", "--repeat", "--loads", "--conditions", "--pings"} & set(_opts(q.args))
        assert not shortened or q.smaller, f"{name} shortens {shortened} without saying so"


def test_bench_args_per_profile() -> None:
    assert run_all.bench_args("negotiation", "quick") == (run_all.QUICK["negotiation"].args,
                                                          run_all.QUICK["negotiation"].smaller)
    assert run_all.bench_args("negotiation", "full") == ((), "")
    assert run_all.bench_args("scale", "full") == (("--full-baseline",), "")
    args, smaller = run_all.bench_args("not_in_the_table", "quick")
    assert args == () and "full size" in smaller


FAST = """
import json, sys
from pathlib import Path
print("fast bench args", sys.argv[1:])
(Path(__file__).parent / "results" / "fast.json").write_text(json.dumps({"value": 3}))
"""
SILENT = """
import time
time.sleep(0.6)
print("silent bench done")
"""
FAILS = """
import sys
print("failing bench")
sys.exit(3)
"""


@pytest.fixture
def fake_bench(tmp_path: Path) -> Path:
    bench = tmp_path / "bench"
    (bench / "results").mkdir(parents=True)
    for name, code in (("fast", FAST), ("silent", SILENT), ("fails", FAILS)):
        (bench / f"bench_{name}.py").write_text(textwrap.dedent(code))
    return bench


def test_a_run_streams_stamps_its_json_and_sums_the_time(fake_bench: Path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(run_all.QUICK, "fast", run_all.Quick(("--tiny",), "tiny form"))
    assert run_all.main(["--only", "fast", "--only", "bench_silent.py"], bench=fake_bench, heartbeat=0.1) == 0
    out = capsys.readouterr().out
    assert "fast bench args ['--tiny']" in out and "silent bench done" in out
    assert re.search(r"\[run_all\] silent: running \d+ s; total \d+ s of the 600 s budget", out)  # the heartbeat
    assert re.search(r"^total \d+\.\d s: within the 600 s budget$", out, re.M)
    data = json.loads((fake_bench / "results" / "fast.json").read_text())
    assert data == {"profile": "quick", "profile_args": ["--tiny"], "profile_smaller": "tiny form", "value": 3}
    assert re.search(r"^fast\s+ok\s+[\d.]+ s  fast\.json$", out, re.M)
    assert re.search(r"^silent\s+ok\s+[\d.]+ s  \(no JSON written\)$", out, re.M)


def test_full_runs_the_defaults_and_the_stamp_says_full(fake_bench: Path, capsys, monkeypatch) -> None:
    monkeypatch.setitem(run_all.QUICK, "fast", run_all.Quick(("--tiny",), "tiny form"))
    assert run_all.main(["--full", "--only", "fast"], bench=fake_bench) == 0
    assert "fast bench args []" in capsys.readouterr().out
    data = json.loads((fake_bench / "results" / "fast.json").read_text())
    assert data["profile"] == "full" and data["profile_args"] == [] and data["profile_smaller"] == ""


def test_over_budget_is_said_plainly_and_a_failure_fails_the_run(fake_bench: Path, capsys) -> None:
    assert run_all.main(["--budget", "0.01", "--only", "silent", "--only", "fails"], bench=fake_bench) == 1
    out = capsys.readouterr().out
    assert re.search(r"^total [\d.]+ s: OVER the 0 s budget by \d+ s$", out, re.M)
    assert "(over budget)" in out
    assert re.search(r"^fails\s+FAILED \(exit 3\)", out, re.M)


def test_argument_errors(fake_bench: Path, capsys) -> None:
    assert run_all.main(["--only", "nosuch"], bench=fake_bench) == 2
    assert "no bench named nosuch" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        run_all.main(["--full", "--quick"], bench=fake_bench)
    assert e.value.code == 2
    with pytest.raises(SystemExit):
        run_all.main(["--budget", "0"], bench=fake_bench)


def test_list_shows_each_profiles_arguments(capsys) -> None:
    assert run_all.main(["--list"]) == 0
    quick = capsys.readouterr().out
    assert re.search(r"^negotiation\s+bench/bench_negotiation\.py --sizes 4,16$", quick, re.M)
    assert run_all.main(["--list", "--full"]) == 0
    full = capsys.readouterr().out
    assert re.search(r"^negotiation\s+bench/bench_negotiation\.py$", full, re.M)
    assert re.search(r"^scale\s+bench/bench_scale\.py --full-baseline$", full, re.M)


def test_the_figures_table_marks_the_profile_and_lists_what_quick_measured_less(tmp_path: Path) -> None:
    (tmp_path / "planner.json").write_text(json.dumps({
        "profile": "quick", "profile_args": ["--calls", "10"], "profile_smaller": "10 calls (full: 2000)",
        "workloads": {"all-20-candidates": {"best_plan": {"p99_ms": 0.5}}}}))
    (tmp_path / "experiment.json").write_text(json.dumps({
        "profile": "quick", "profile_args": ["--planners-only"], "profile_smaller": "",
        "timings": {"planners": {"wall_s": 33.5}}}))
    (tmp_path / "piecewise.json").write_text(json.dumps({"target": {"worst_ratio": 1.2}}))
    lines = summary.table({"planner.json", "experiment.json"}, results=tmp_path)
    row = {line[:48].strip(): line for line in lines[1:len(summary.ROWS) + 1]}
    assert row["planning call, 20 candidates, p99 (ms)"].endswith("planner.json quick*")
    assert " 0.50 " in row["planning call, 20 candidates, p99 (ms)"]
    assert row["150-run paper-5.3, both planners, 2 workers (s)"].endswith("experiment.json quick")
    assert row["piecewise / constant p_e, worst ratio"].endswith("piecewise.json by hand (not from this run)")
    assert row["agentd RSS, example mission (MB)"].endswith("  -")
    assert lines[len(summary.ROWS) + 1].startswith("* the quick profile ran this bench smaller")
    assert lines[len(summary.ROWS) + 2:] == ["  planner.json: 10 calls (full: 2000)"]

