"""`agentd verify` as a user runs it: exit codes, the trace, the search, JSON and the export."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from agentd.cli import main as agentd_main
from agentd.timing.cli import main


def test_safe_budget_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert agentd_main(["verify", "--planning", "2"]) == 0
    out = capsys.readouterr().out
    assert "A[] not Perceptor.Error: holds" in out and "states" in out


def test_unsafe_budget_prints_the_timed_trace_and_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--planning", "4"]) == 1
    out = capsys.readouterr().out
    assert "VIOLATED" in out and "counterexample (timed trace):" in out
    lines = [line for line in out.splitlines() if line.startswith("  t=")]
    assert "Perceptor" in lines[-1] and "DEADLINE MISSED" in lines[-1]


def test_search_reports_2_and_the_trace_at_3(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--search"]) == 0
    out = capsys.readouterr().out
    assert "largest safe Planning budget: 2 s" in out and "with Planning = 3 s the deadline can be missed" in out
    assert main(["--search", "--non-strict"]) == 0
    assert "largest safe Planning budget: 3 s" in capsys.readouterr().out


def test_json_output(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--planning", "4", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["safe"] is False and data["states"] > 0 and data["trace"][-1]["event"] == "deadline_missed"
    assert main(["--search", "--json", "--tick", "0.5"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["max_safe_planning_s"] == 2.5 and data["above"]["safe"] is False


def test_uppaal_export_needs_no_checker(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "/nonexistent")  # no spin, no gcc: the export still works
    target = tmp_path / "agent.xml"
    assert main(["--planning", "3", "--uppaal", str(target)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert ET.parse(target).getroot().tag == "nta"
    assert main(["--planning", "3"]) == 1
    assert "SPIN model checker is not installed" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--planning", "-1"], ["--tick", "0"], ["--planning", "x"],
                                  ["--strict", "--non-strict"]])
def test_bad_usage_exits_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = int(exc.code or 0)
    assert code == 2
    assert "agentd verify" in capsys.readouterr().err


def test_console_script_runs_verify() -> None:
    done = subprocess.run([sys.executable, "-m", "agentd.cli", "verify", "--planning", "4"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "DEADLINE MISSED" in done.stdout
