"""A real third-party ground station (MAVProxy, from PyPI) drives a ``sitl`` process.

MAVProxy connects the way it connects to any autopilot (``--master=udpout:``),
loads a QGC WPL 110 mission file with ``wp load``, downloads it back with
``wp list`` and ``wp save``, arms and starts the mission, and we read its own
console output to see that it decoded our PX4 flight modes and mission
progress. MAVProxy is installed by ``make setup`` (tests/requirements-mavproxy.txt).
"""

from __future__ import annotations

import importlib.util
import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import GeoPoint, enu_to_geo
from sitl.testing import MavClient, SitlProcess

ORIGIN = GeoPoint(lat=40.85, lon=14.27, alt=0.0)
MODULES = "wp,param,mode,arm,cmdlong,misc"  # MAVProxy's non-interactive core: no GUI, no opencv


class Console:
    """MAVProxy on pipes: write commands, wait for lines matching a pattern."""

    def __init__(self, argv: list[str], cwd: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "HOME": str(cwd)}  # HOME: no ~/.mavinit.scr
        self.proc = subprocess.Popen(argv, cwd=cwd, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.transcript: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def say(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float = 15.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.transcript.append(line)
            if m := rx.search(line):
                return m
        raise AssertionError(f"MAVProxy never printed /{pattern}/; transcript:\n" + "\n".join(self.transcript[-40:]))

    def expect_all(self, patterns: list[str], timeout: float) -> None:
        """Every pattern printed, in any order (MAVProxy reports from several messages)."""
        pending = [re.compile(p) for p in patterns]
        deadline = time.monotonic() + timeout
        while pending and (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                break
            self.transcript.append(line)
            pending = [rx for rx in pending if not rx.search(line)]
        if pending:
            raise AssertionError(f"MAVProxy never printed {[rx.pattern for rx in pending]}; transcript:\n"
                                 + "\n".join(self.transcript[-40:]))

    def close(self) -> None:
        """End of input is MAVProxy's way out ('exit' needs requireexit); SIGTERM, then kill, if not."""
        if self.proc.poll() is None:
            assert self.proc.stdin is not None
            self.proc.stdin.close()
            for stop in (lambda: None, self.proc.terminate, self.proc.kill):
                stop()
                try:
                    self.proc.wait(5)
                    return
                except subprocess.TimeoutExpired:
                    continue


def write_mission(path: Path) -> list[list[float]]:
    """A QGC WPL 110 file (PX4 numbering: row 0 is the first real item); its rows as numbers."""
    rows = [[0, 1, 3, 22, 0, 0, 0, 0, 0, 0, 30, 1]]  # take off where we stand, to 30 m
    for seq, (east, north, hold) in enumerate([(0, 400, 5), (400, 400, 0), (400, 0, 0)], start=1):
        lat, lon = enu_to_geo(ORIGIN, east, north)
        rows.append([seq, 0, 3, 16, hold, 0, 0, 0, round(lat, 7), round(lon, 7), 30, 1])
    rows.append([4, 0, 2, 20, 0, 0, 0, 0, 0, 0, 0, 1])  # return to launch
    path.write_text("QGC WPL 110\n" + "".join("\t".join(str(v) for v in r) + "\n" for r in rows))
    return rows


def read_mission(path: Path) -> list[list[float]]:
    lines = path.read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110")
    return [[float(v) for v in line.split("\t")] for line in lines[1:] if line.strip()]


def same_items(a: list[list[float]], b: list[list[float]]) -> bool:
    """Row for row; column 1 (current) is the vehicle's; MAVProxy saves lat/lon with 6 decimals."""
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b):
        for col, (x, y) in enumerate(zip(ra, rb)):
            if col == 1:
                continue
            if abs(x - y) > (5.1e-7 if col in (8, 9) else 1e-4):
                return False
    return True


def test_mavproxy_loads_lists_and_flies_a_mission(tmp_path):
    assert importlib.util.find_spec("MAVProxy") is not None, \
        "MAVProxy is missing: make setup installs it from tests/requirements-mavproxy.txt"
    sysid = 41
    mission = tmp_path / "mission.txt"
    rows = write_mission(mission)
    with SitlProcess(sysid, "--home", "40.85,14.27,0", "--speedup", "40", "--altitude", "30",
                     log_path=str(tmp_path / "sitl.log")) as sitl, MavClient(bind_port=sitl.onboard_port) as onboard:
        console = Console([sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{sitl.port}",
                           f"--default-modules={MODULES}", f"--state-basedir={tmp_path / 'state'}"], tmp_path)
        try:
            console.expect(rf"online system {sysid}")
            console.expect(r"Mode LOITER")  # our PX4 AUTO.LOITER, decoded by MAVProxy
            console.expect(r"Received \d+ parameters")
            console.say("wp load mission.txt")
            console.expect(r"Sent all 5 waypoints")
            console.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")

            console.say("wp list")
            listed = [console.expect(r"^(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1=") for _ in rows]
            assert [(int(m[1]), int(m[2])) for m in listed] == [(int(r[3]), int(r[2])) for r in rows]
            for m, r in zip(listed, rows):
                assert abs(float(m[3]) - r[8]) < 2e-7 and abs(float(m[4]) - r[9]) < 2e-7 and float(m[5]) == r[10]
            console.expect(r"Saved 5 waypoints")
            console.say("wp save out.txt")
            console.expect(r"Saved 5 waypoints to out.txt")
            assert same_items(read_mission(tmp_path / "out.txt"), rows)  # item for item

            console.say("arm throttle")
            console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
            console.say("long MISSION_START 0 0")
            console.expect(r"MISSION_START: ACCEPTED")
            # MAVProxy decodes the PX4 modes and announces each new current item (from MISSION_CURRENT)
            console.expect_all([r"Mode MISSION", r"waypoint 1\b", r"waypoint 2\b", r"waypoint 3\b",
                                r"waypoint 4\b", r"Mode RTL", r"AP: Mission finished",
                                r"AP: Landed, disarmed", r"^DISARMED"], timeout=40)  # landed at home
            reached = [m.seq for m in onboard.drain() if m.get_type() == "MISSION_ITEM_REACHED"]
            assert reached == [0, 1, 2, 3, 4]

            console.say("wp clear")  # MISSION_CLEAR_ALL from a real GCS
            console.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
            onboard.drain()
            current = onboard.wait("MISSION_CURRENT", 3)
            assert current.total == 65535 and current.mission_state == mavlink.MISSION_STATE_NO_MISSION
        finally:
            console.close()
        assert console.proc.returncode is not None
