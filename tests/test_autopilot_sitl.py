"""The Autopilot flying a real ``sitl`` process over MAVLink/UDP on 127.0.0.1, default ports."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from agentd.autopilot import Autopilot, LinkError, companion_system_id, default_url, itinerary_to_items
from agentd.autopilot.link import VEHICLE_PORT_BASE
from agentd.model.mission import GeoOrigin

pytestmark = pytest.mark.fleet

ORIGIN = GeoOrigin(lat=40.85, lon=14.27, alt=0.0)  # the sitl's default home
WAYPOINTS = [((150.0, 0.0), 0.0), ((150.0, 150.0), 3.0), ((0.0, 150.0), 0.0)]


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


async def _open_on_free_id() -> tuple[int, Autopilot]:
    """An Autopilot listening on 14540+N for the first N in 30..40 whose two ports are free."""
    for vid in range(30, 41):
        if not _udp_port_free(VEHICLE_PORT_BASE + vid):
            continue
        ap = Autopilot(default_url(vid), origin=ORIGIN, source_system=companion_system_id(vid), target_system=vid)
        try:
            await ap.open()  # holds 14540+N from now on
        except LinkError:
            continue
        return vid, ap
    raise AssertionError("no vehicle id in 30..40 has free ports")


def test_upload_download_fly_three_waypoints_and_rtl_on_a_real_sitl() -> None:
    log = tempfile.NamedTemporaryFile(prefix="sitl-", suffix=".log", delete=False)
    proc: subprocess.Popen[bytes] | None = None

    async def main() -> None:
        nonlocal proc
        vid, ap = await _open_on_free_id()
        proc = subprocess.Popen([sys.executable, "-m", "sitl.cli", "--id", str(vid), "--speedup", "10"],
                                stdout=subprocess.DEVNULL, stderr=log, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            await ap.connect(timeout=10.0)
            assert ap.flavour is not None and ap.flavour.value == "px4" and ap.link_ok
            items = itinerary_to_items(WAYPOINTS, origin=ORIGIN, altitude_m=30.0)
            await ap.upload_mission(items, timeout=1.0, retries=3)
            held = await ap.download_mission(timeout=1.0)
            assert [it.seq for it in held] == [0, 1, 2]
            for want, got in zip(items, held):  # item for item, as the wire carries it
                assert (got.frame, got.command, got.x, got.y, got.z, got.param1, got.param4) == \
                       (want.frame, want.command, want.x, want.y, want.z, want.param1, want.param4)
            reached: list[int] = []
            ap.on_reached(reached.append)
            await ap.start_mission()
            # 3 legs of 150 m at 15 m/s, 10 s climb and a 3 s hold: ~43 mission s, ~4.3 wall s at speedup 10
            await ap.wait_for(lambda t: t.last_reached == 2, timeout=20.0)
            assert reached == [0, 1, 2]
            # position streams at 4 Hz wall: the snapshot catches up with the last waypoint shortly
            t = await ap.wait_for(lambda t: math_close(t.east, 0.0) and math_close(t.north, 150.0), timeout=2.0)
            assert t.alt == pytest.approx(30.0, abs=1.0) and t.armed and t.gps_ok and t.fuel is not None
            await ap.return_to_launch()
            await ap.wait_for(lambda t: t.mode == "AUTO.RTL", timeout=5.0)
            landed = await ap.wait_for(lambda t: t.landed is True, timeout=20.0)
            assert math_close(landed.east, 0.0) and math_close(landed.north, 0.0)
            assert ap.counters["malformed"] == 0 and ap.counters["nacks"] == 0
        finally:
            await ap.close()

    t0 = time.monotonic()
    try:
        asyncio.run(asyncio.wait_for(main(), 60))
    except BaseException:
        log.flush()
        with open(log.name, errors="replace") as f:
            sys.stderr.write("---- sitl log ----\n" + f.read()[-4000:])
        raise
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        log.close()
        os.unlink(log.name)
    assert time.monotonic() - t0 < 30


def math_close(a: float | None, b: float) -> bool:
    return a is not None and abs(a - b) < 1.0
