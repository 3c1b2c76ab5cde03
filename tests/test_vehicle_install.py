"""agentd runs on a companion computer with only the vehicle's dependencies: no matplotlib, no gcs, no sitl.

The vehicle's environment is built, not pretended: a fresh interpreter with no
site-packages at all (``python -I -S``) whose path holds only the ``agentd``
package and the distributions that ``[project.dependencies]`` pulls in,
transitively (linked from this environment's site-packages). Anything else
agentd tried to import would fail there. In it the daemon answers ``--help``,
imports every one of its modules, and, started with the shipped systemd unit's
command line, connects to a sitl vehicle and stops cleanly on SIGTERM.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import signal
import socket
import subprocess
import tomllib
from pathlib import Path

import pytest

from agentd.security import generate_keypair
from agentd.testing import VehicleEnvironment, vehicle_distributions, vehicle_environment
from sitl.testing import SitlProcess, wait_until

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
UNIT = ROOT / "deploy" / "systemd" / "agentd@.service"
MISSION = ROOT / "deploy" / "missions" / "example.yaml"
NOT_ON_A_VEHICLE = {"matplotlib", "pytest", "hypothesis"}
ABSENT = {"matplotlib", "gcs", "sitl", "pytest"}  # must not be importable on the vehicle
AGENTD = PYPROJECT["project"]["scripts"]["agentd"]  # the console script's entry point


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory: pytest.TempPathFactory) -> VehicleEnvironment:
    """An interpreter with only agentd and the vehicle's distributions."""
    return vehicle_environment(ROOT, tmp_path_factory.mktemp("vehicle"))


def test_the_vehicle_dependencies_hold_no_plotting_and_make_installs_every_extra() -> None:
    names = set(vehicle_distributions(ROOT / "pyproject.toml"))
    assert {"eclipse-zenoh", "pymavlink", "cryptography"} <= names
    assert not names & NOT_ON_A_VEHICLE, names & NOT_ON_A_VEHICLE
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert any(r.startswith("matplotlib") for r in extras["gcs"]) and any(r.startswith("matplotlib") for r in extras["sim"])
    installed = re.search(r"pip install -q -e '\.\[([a-z,]+)\]'", (ROOT / "Makefile").read_text())
    assert installed is not None and set(installed.group(1).split(",")) == set(extras)


def test_agentd_help_and_every_module_with_only_the_vehicle_dependencies(vehicle: VehicleEnvironment) -> None:
    r = subprocess.run(vehicle.argv(AGENTD, "agentd", "--help"), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("usage: agentd") and "--state-dir" in r.stdout and "--zenoh-config" in r.stdout
    r = subprocess.run(vehicle.argv("imports", *sorted(ABSENT)), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr  # a module importing something the vehicle lacks fails here
    seen = json.loads(r.stdout)
    assert "agentd.daemon.agent" in seen["imported"] and "agentd.autopilot.dialects.ardupilot" in seen["imported"]
    assert set(seen["absent"]) == ABSENT  # the environment really lacks them
    assert "zenoh" in seen["loaded"] and "pymavlink" in seen["loaded"]


def read_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """A systemd unit file as section -> key -> values (a key may repeat, e.g. EnvironmentFile)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current: dict[str, list[str]] | None = None
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        key, eq, value = line.partition("=")
        assert current is not None and eq and key.strip() == key, f"{path.name}:{n}: not a unit line: {line!r}"
        current.setdefault(key, []).append(value)
    return sections


def unit_exec_start() -> list[str]:
    """The unit's ExecStart, split as systemd splits it (``$VAR`` unquoted is several words)."""
    unit = read_unit(UNIT)
    service = unit["Service"]
    assert service["Restart"] == ["always"] and service["RestartPreventExitStatus"] == ["2"]
    assert service["StateDirectory"] == ["agentd/%i"] and unit["Unit"]["StartLimitIntervalSec"] == ["0"]
    assert service["KillSignal"] == ["SIGTERM"] and unit["Install"]["WantedBy"] == ["multi-user.target"]
    (exec_start,) = service["ExecStart"]
    return shlex.split(exec_start)


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_accepts_the_unit(tmp_path: Path) -> None:
    """systemd's own checker: every key known, every value valid; only the binary is absent on a dev machine."""
    unit = tmp_path / "agentd@1.service"
    unit.write_text(UNIT.read_text())
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True, timeout=60)
    complaints = [line for line in (r.stdout + r.stderr).splitlines()
                  if line.strip() and "/opt/agentd/bin/agentd is not executable" not in line]
    assert not complaints, "\n".join(complaints)


@pytest.mark.fleet
def test_the_systemd_unit_starts_a_daemon_that_flies_a_sitl_and_stops_cleanly(
        vehicle: VehicleEnvironment, tmp_path: Path) -> None:
    etc, state = tmp_path / "etc", tmp_path / "var-lib-agentd-1"
    _, public = generate_keypair(tmp_path / "gcs-keys", "gcs")
    (etc / "trusted-keys").mkdir(parents=True)
    (etc / "trusted-keys" / "gcs.pub").write_bytes(public.read_bytes())  # the operator's key, as installed
    (etc / "zenoh.json5").write_text((ROOT / "deploy" / "zenoh" / "peer.json5").read_text())
    exec_start = unit_exec_start()
    binary, options = exec_start[0], exec_start[1:]
    assert binary == "/opt/agentd/bin/agentd" and "$AGENTD_ARGS" in options
    with SitlProcess(1, "--mission", str(MISSION), "--speedup", "5", log_path=str(tmp_path / "sitl.log")) as sitl:
        port = free_tcp_port()
        agentd_args = ["--mission", str(MISSION), "--mavlink", f"udpin:127.0.0.1:{sitl.onboard_port}",
                       "--listen", f"tcp/127.0.0.1:{port}"]
        argv: list[str] = []
        for word in options:  # what systemd does with the specifiers and the environment
            if word == "$AGENTD_ARGS":
                argv += agentd_args
            else:
                argv.append(word.replace("%i", "1").replace("${STATE_DIRECTORY}", str(state))
                            .replace("/etc/agentd", str(etc)))
        log = tmp_path / "agentd.log"
        with open(log, "wb") as err:
            proc = subprocess.Popen(vehicle.argv(AGENTD, "agentd", *argv),
                                    stdout=subprocess.DEVNULL, stderr=err)

        def events() -> list[str]:
            return [json.loads(line).get("event") for line in log.read_text().splitlines() if line.startswith("{")]

        try:
            assert wait_until(lambda: "autopilot.connected" in events() or proc.poll() is not None, 90, every=0.2)
            assert proc.poll() is None, log.read_text()
            assert "autopilot.connected" in events() and "agent.started" in events()
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(30) == 0, log.read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert "agent.stopped" in events()
    assert (state / "mission.msgpack").exists() and (state / "counters.json").exists()


def free_tcp_port() -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

