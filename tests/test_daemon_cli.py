"""``agentd`` command line: help, bad input named clearly, unsafe timing refused at start-up."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def agentd(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "agentd.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_help_explains_every_option() -> None:
    r = agentd("--help")
    assert r.returncode == 0
    for flag in ("--id", "--fleet", "--zenoh-config", "--mavlink", "--mission", "--state-dir", "--log-level",
                 "--log-format", "--planning-budget", "--trusted-keys", "--zenoh-acl"):
        assert flag in r.stdout


def test_unsafe_planning_budget_is_refused_with_the_counterexample(tmp_path: Path) -> None:
    r = agentd("--id", "1", "--mission", str(MISSION), "--state-dir", str(tmp_path), "--deadline", "0.5",
               "--planning-budget", "0.3")
    assert r.returncode == 1
    assert "refusing to start" in r.stderr and "largest safe Planning budget" in r.stderr
    assert "Planning" in r.stderr and "deadline" in r.stderr


def test_a_vehicle_not_in_the_mission_is_a_usage_error(tmp_path: Path) -> None:
    r = agentd("--id", "9", "--mission", str(MISSION), "--state-dir", str(tmp_path))
    assert r.returncode == 2
    assert "example.yaml" in r.stderr and "vehicles" in r.stderr and "vehicle 9" in r.stderr


def test_a_bad_mission_file_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nroi: nope\n")
    r = agentd("--id", "1", "--mission", str(bad), "--state-dir", str(tmp_path / "s"))
    assert r.returncode == 2 and "bad.yaml" in r.stderr


def test_bad_flag_values_exit_2() -> None:
    r = agentd("--id", "0")
    assert r.returncode == 2 and "--id" in r.stderr


def test_a_missing_or_malformed_acl_is_named_and_refused(tmp_path: Path) -> None:
    r = agentd("--id", "1", "--mission", str(MISSION), "--state-dir", str(tmp_path / "s"),
               "--zenoh-acl", str(tmp_path / "nope.json5"))
    assert r.returncode == 1 and "nope.json5" in r.stderr, r.stderr
    bad = tmp_path / "acl.json5"
    bad.write_text("{enabled: maybe,")
    r = agentd("--id", "1", "--mission", str(MISSION), "--state-dir", str(tmp_path / "s"), "--zenoh-acl", str(bad))
    assert r.returncode == 1 and "bad Zenoh configuration" in r.stderr, r.stderr
