"""A fleet of ``sitl`` processes at 10x: do they keep their telemetry rates, and what do they cost?

Starts N vehicles (default 16) on one shared fleet clock at the given speedup,
gives each a looping patrol mission so that every one of them is flying, then
listens to all of their onboard links for a window of wall time and reports,
per process: message rates (wall-clock Hz: telemetry rates are wall-clock by
design, whatever the speedup), the largest gap between HEARTBEATs, mission
items reached, CPU % (utime+stime from /proc over the window) and resident
memory. Writes bench/results/sitl_fleet.json.

Run: .venv/bin/python bench/bench_sitl_fleet.py [--vehicles 16] [--speedup 10] [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import selectors
import statistics
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import GeoPoint, enu_to_geo, to_e7
from sitl.testing import MavClient, SitlProcess, decode

OUT = Path(__file__).resolve().parent / "results" / "sitl_fleet.json"
ORIGIN = GeoPoint(lat=40.85, lon=14.27, alt=0.0)
EXPECTED_HZ = {"HEARTBEAT": 1.0, "GLOBAL_POSITION_INT": 4.0, "SYS_STATUS": 1.0, "BATTERY_STATUS": 1.0}
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime


def memory_kb(pid: int) -> dict[str, int]:
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(value.split()[0])
    return out


def patrol(sysid: int, index: int) -> list[Any]:
    """A 600 m square from home, turned by 360/16 degrees per vehicle, flown six times round."""
    a = math.radians(22.5 * index)
    square = [(0.0, 600.0), (600.0, 600.0), (600.0, 0.0), (0.0, 0.0)]
    corners = [(x * math.cos(a) - y * math.sin(a), x * math.sin(a) + y * math.cos(a)) for x, y in square]
    items = []
    for seq, (east, north) in enumerate(corners * 6):
        lat, lon = enu_to_geo(ORIGIN, east, north)
        items.append(mavlink.MAVLink_mission_item_int_message(
            sysid, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
            0, 0, 0, 0, to_e7(lat), to_e7(lon), 30.0, 0))
    return items


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicles", type=int, default=16)
    p.add_argument("--speedup", type=float, default=10.0)
    p.add_argument("--seconds", type=float, default=20.0, help="measurement window, wall seconds")
    args = p.parse_args(argv)
    n = args.vehicles
    epoch = time.time()
    home = f"{ORIGIN.lat},{ORIGIN.lon},{ORIGIN.alt}"
    procs = [SitlProcess(i, "--home", home, "--speedup", str(args.speedup), "--clock-epoch", str(epoch),
                         "--burn-per-m", "0.005", "--log-level", "WARNING") for i in range(1, n + 1)]
    clients: list[MavClient] = []
    try:
        t_start = time.monotonic()
        for proc in procs:
            proc.__enter__()
        for proc in procs:
            clients.append(MavClient(bind_port=proc.onboard_port, vehicle=proc.address))
        for c in clients:
            c.wait("HEARTBEAT", 30)
        startup_s = time.monotonic() - t_start
        for i, (proc, c) in enumerate(zip(procs, clients)):
            sysid = proc.vehicle_id
            assert c.upload(sysid, patrol(sysid, i)) == mavlink.MAV_MISSION_ACCEPTED
            assert c.command(sysid, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED
            assert c.command(sysid, mavlink.MAV_CMD_MISSION_START) == mavlink.MAV_RESULT_ACCEPTED
        for c in clients:
            c.drain()
        print(f"{n} vehicles up in {startup_s:.1f} s, flying; measuring {args.seconds:g} s of wall time", flush=True)

        sel = selectors.DefaultSelector()
        for i, c in enumerate(clients):
            c.sock.setblocking(False)
            sel.register(c.sock, selectors.EVENT_READ, i)
        counts: list[Counter[str]] = [Counter() for _ in range(n)]
        last_hb: list[float | None] = [None] * n
        max_gap = [0.0] * n
        cpu0 = [cpu_seconds(pr.proc.pid) for pr in procs]  # type: ignore[union-attr]
        t0 = time.monotonic()
        while (now := time.monotonic()) - t0 < args.seconds:
            for key, _ in sel.select(timeout=0.1):
                i = key.data
                try:
                    while True:
                        data, _ = clients[i].sock.recvfrom(65536)
                        for m in decode(data):
                            counts[i][m.get_type()] += 1
                            if m.get_type() == "HEARTBEAT":
                                t = time.monotonic()
                                if last_hb[i] is not None:
                                    max_gap[i] = max(max_gap[i], t - last_hb[i])
                                last_hb[i] = t
                except BlockingIOError:
                    pass
        wall = time.monotonic() - t0
        cpu1 = [cpu_seconds(pr.proc.pid) for pr in procs]  # type: ignore[union-attr]
        mem = [memory_kb(pr.proc.pid) for pr in procs]  # type: ignore[union-attr]
        load = os.getloadavg()
    finally:
        for c in clients:
            c.close()
        codes = [proc.stop() for proc in procs if proc.proc is not None]

    per: list[dict[str, Any]] = []
    for i in range(n):
        got = counts[i]
        per.append({
            "vehicle": i + 1,
            "hz": {t: round(got[t] / wall, 3) for t in sorted(got)},
            "messages_per_s": round(sum(got.values()) / wall, 2),
            "max_heartbeat_gap_s": round(max_gap[i], 3),
            "items_reached": got["MISSION_ITEM_REACHED"],
            "cpu_percent": round(100 * (cpu1[i] - cpu0[i]) / wall, 2),
            "rss_mb": round(mem[i].get("VmRSS", 0) / 1024, 1),
            "peak_rss_mb": round(mem[i].get("VmHWM", 0) / 1024, 1),
        })

    def spread(key: str, sub: str | None = None) -> dict[str, float]:
        values = [v[key][sub] if sub else v[key] for v in per]
        return {"min": min(values), "mean": round(statistics.fmean(values), 3), "max": max(values)}

    summary = {
        "heartbeat_hz": spread("hz", "HEARTBEAT"),
        "global_position_int_hz": spread("hz", "GLOBAL_POSITION_INT"),
        "messages_per_s": spread("messages_per_s"),
        "max_heartbeat_gap_s": spread("max_heartbeat_gap_s"),
        "cpu_percent": spread("cpu_percent"),
        "rss_mb": spread("rss_mb"),
        "items_reached": spread("items_reached"),
        "cpu_percent_total": round(sum(v["cpu_percent"] for v in per), 1),
    }
    result = {
        "bench": "sitl_fleet",
        "vehicles": n,
        "speedup": args.speedup,
        "window_wall_s": round(wall, 2),
        "startup_s": round(startup_s, 2),
        "expected_hz_wall": EXPECTED_HZ,
        "exit_codes": codes,
        "load_average_1_5_15": [round(x, 2) for x in load],
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "summary": summary,
        "per_vehicle": per,
    }
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2) + "\n")

    print(f"{'id':>3} {'HB Hz':>6} {'GPI Hz':>7} {'msg/s':>6} {'HB gap':>7} {'reached':>7} {'CPU %':>6} {'RSS MB':>7}")
    for v in per:
        print(f"{v['vehicle']:>3} {v['hz'].get('HEARTBEAT', 0):>6.2f} {v['hz'].get('GLOBAL_POSITION_INT', 0):>7.2f} "
              f"{v['messages_per_s']:>6.1f} {v['max_heartbeat_gap_s']:>7.2f} {v['items_reached']:>7} "
              f"{v['cpu_percent']:>6.2f} {v['rss_mb']:>7.1f}")
    s = summary
    print(f"HEARTBEAT {s['heartbeat_hz']['min']:.2f}-{s['heartbeat_hz']['max']:.2f} Hz (expected 1), "
          f"GLOBAL_POSITION_INT {s['global_position_int_hz']['min']:.2f}-{s['global_position_int_hz']['max']:.2f} Hz "
          f"(expected 4), CPU {s['cpu_percent']['mean']:.2f}% mean / {s['cpu_percent_total']:.1f}% total, "
          f"RSS {s['rss_mb']['mean']:.1f} MB mean; load average {load[0]:.2f}")
    print(f"wrote {OUT}")
    ok = all(code == 0 for code in codes) and s["heartbeat_hz"]["min"] >= 0.9 and \
        s["global_position_int_hz"]["min"] >= 3.6
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
