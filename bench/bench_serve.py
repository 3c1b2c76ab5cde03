"""What the live map costs: page load to first live frame, and the server's CPU at 16 vehicles x 200 targets.

A real ``gcs serve`` process (real Zenoh, real aiohttp, one headless Chromium
page open, as an operator would have it) watches a *synthetic* fleet: one
process that speaks the vehicle side over Zenoh for 16 vehicles (liveliness
tokens, a ``state`` every 0.5 s each: twice what agentd sends in a 16-vehicle fleet
(``wire.state_period_s``), so the figures err on the heavy side; a full-sized
status reply to every query, an observation now and then) on a 200-target
mission. A real 16-vehicle agentd fleet would not fit the shared 2-core
machine next to the browser; the server cannot tell the difference, its code
path is the same. Baseline, same run, same fleet: ``gcs watch --interval 0.5``
(the terminal's way of watching the fleet at 2 Hz). CPU is user+system time
of the process over the window, from /proc.

    .venv/bin/python bench/bench_serve.py [--seconds 20] [--loads 5]

Prints a table and writes bench/results/serve.json.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agentd import wire  # noqa: E402
from agentd.security import generate_keypair  # noqa: E402
from agentd.transport.keys import Keys  # noqa: E402
from gcs.serve_testing import MissingBrowser, ServeProcess, chromium, quit_browser  # noqa: E402
from sitl.fleet import free_port_base  # noqa: E402

VEHICLES, TARGETS, SIDE_M = 16, 200, 3000.0
TICKS = os.sysconf("SC_CLK_TCK")


def write_mission(path: Path, rng: random.Random) -> None:
    """A 3 km square with 200 targets and 16 homes (validated by gcs serve as it loads it)."""
    targets = []
    while len(targets) < TARGETS:
        x, y = round(rng.uniform(50, SIDE_M - 50), 1), round(rng.uniform(50, SIDE_M - 50), 1)
        if not (1350 <= x <= 1650 and 1350 <= y <= 1650):  # clear of the no-fly zone and its margin
            targets.append({"id": f"t{len(targets):03d}", "position": [x, y], "p_e": 1.0e-3})
    mission = {"name": "bench-16x200", "revision": 1, "origin": {"lat": 40.85, "lon": 14.27, "alt": 0.0},
               "altitude_m": 60.0, "roi": [[0, 0], [SIDE_M, 0], [SIDE_M, SIDE_M], [0, SIDE_M]], "targets": targets,
               "vehicles": [{"id": v, "home": [20.0 + 10 * v, 20.0]} for v in range(1, VEHICLES + 1)],
               "v0": 15.0, "step_s": 1.0, "t_obs": 2.0, "t_w": 60.0, "epoch_s": 2.0, "beta": 0.8,
               "nfz_margin_m": 15.0, "no_fly_zones": [{"id": "block", "polygon": [[1400, 1400], [1600, 1400], [1600, 1600], [1400, 1600]]}]}
    path.write_text(yaml.safe_dump(mission))


async def fake_fleet(endpoint: str, mission_path: Path, seconds: float) -> None:
    """16 vehicles' worth of Zenoh traffic: tokens, states at 2 Hz, status replies, observations."""
    from agentd.transport.zenoh_transport import ZenohTransport, make_config

    rng = random.Random(7)
    targets = yaml.safe_load(mission_path.read_text())["targets"]
    keys = Keys("bench")
    t = await ZenohTransport.open(make_config(listen=[endpoint]))
    pos = {v: [20.0 + 10 * v, 20.0] for v in range(1, VEHICLES + 1)}
    goal = {v: rng.choice(targets) for v in pos}
    start = time.monotonic()

    def status(v: int) -> dict:
        return {"vehicle": v, "t": 0.0, "mission": "bench-16x200", "revision": 1, "constraints": [],
                "position": pos[v], "alt": 60.0, "fuel": 90.0, "mode": "AUTO.MISSION", "active_intention": "planning",
                "epoch": 1, "committed": goal[v]["id"], "itinerary": [[goal[v]["id"], 12.0]] * 6,
                "mavlink_mission": [[408500000 + 1000 * i, 142700000 + 1000 * i, 60.0, 0.0] for i in range(4)],
                "peers_alive": sorted(set(pos) - {v}), "failures": [], "link_ok": True, "recalled": False,
                "low_fuel": False, "counters": {f"counter_{i}": i for i in range(40)} | {"deadline_misses": 0},
                "round_ms": [1.5] * 20, "negotiation_ms_samples": [2.5] * 200}

    decls = []
    for v in pos:
        decls.append(t.queryable(keys.status(v), lambda k, p, v=v: wire.encode(
            wire.StatusReply(vehicle=v, t=time.monotonic() - start, status=status(v)))))
        decls.append(t.liveliness_token(keys.alive(v)))
    seq = 0
    while time.monotonic() - start < seconds:
        now = time.monotonic() - start
        for v, p in pos.items():
            gx, gy = goal[v]["position"]
            dx, dy = gx - p[0], gy - p[1]
            d = max(1e-6, (dx * dx + dy * dy) ** 0.5)
            step = min(d, 7.5)  # 15 m/s for 0.5 s
            p[0], p[1] = p[0] + dx / d * step, p[1] + dy / d * step
            if d < 1.0:
                await t.publish(keys.obs(v), wire.encode(wire.Observation(vehicle=v, target=goal[v]["id"], t=now, seq=seq)))
                seq += 1
                goal[v] = rng.choice(targets)
            await t.publish(keys.state(v), wire.encode(wire.VehicleState(
                vehicle=v, t=now, position=(p[0], p[1]), alt=60.0, fuel=90.0, mode="AUTO.MISSION", intention="planning",
                committed=goal[v]["id"], epoch=int(now / 2), revision=1, constraints="")))
        await asyncio.sleep(0.5)
    for d in decls:
        d.close()
    await t.close()


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def cpu_share(pid: int, seconds: float, label: str) -> float:
    """Share of one core the process used over the next ``seconds``, with progress every few seconds."""
    c0, t0 = cpu_s(pid), time.monotonic()
    while (left := seconds - (time.monotonic() - t0)) > 0:
        time.sleep(min(5.0, left))
        print(f"  {label}: {time.monotonic() - t0:4.0f}/{seconds:.0f} s, {100 * (cpu_s(pid) - c0) / (time.monotonic() - t0):.1f}% so far",
              flush=True)
    return (cpu_s(pid) - c0) / (time.monotonic() - t0)


def first_frame_ms(browser, url: str) -> tuple[float, int]:
    """Load the page; milliseconds from navigation start to the first live frame drawn, and vehicles in it."""
    browser.get("about:blank")
    browser.get(url)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        got = browser.execute_script("return window.gcs && window.gcs.firstFrameMs !== undefined ? "
                                     "[window.gcs.firstFrameMs, window.gcs.frame.vehicles.length] : null")
        if got:
            return float(got[0]), int(got[1])
        time.sleep(0.02)
    raise RuntimeError("no live frame within 10 s")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0, help="CPU measuring window per process (default 20)")
    p.add_argument("--loads", type=int, default=5, help="page loads timed (default 5)")
    p.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "serve.json")
    p.add_argument("--fake-fleet", nargs=3, metavar=("ENDPOINT", "MISSION", "SECONDS"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.fake_fleet:
        asyncio.run(fake_fleet(args.fake_fleet[0], Path(args.fake_fleet[1]), float(args.fake_fleet[2])))
        return 0
    try:
        quit_browser(chromium())  # fail now, not after the fleet is up
    except MissingBrowser as e:
        print(f"bench_serve: {e}", file=sys.stderr)
        return 2
    load_before = os.getloadavg()[0]  # the machine is shared: the numbers mean little without it
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        mission = work / "mission.yaml"
        write_mission(mission, random.Random(1))
        endpoint = f"tcp/127.0.0.1:{free_port_base(1) + 1}"
        total = 2 * args.seconds + 60
        fleet = subprocess.Popen([sys.executable, __file__, "--fake-fleet", endpoint, str(mission), str(total)])
        browser = None
        try:
            time.sleep(2.0)
            common = ["--fleet", "bench", "--connect", endpoint]
            generate_keypair(work / "keys", "gcs")  # with a key, as an operator runs it: zones are polled too
            with ServeProcess(["--listen", "127.0.0.1:0", "--mission", str(mission), "--rate", "2",
                               "--key", str(work / "keys" / "gcs.key"), *common],
                              work / "serve.log") as srv:
                browser = chromium()
                loads = [first_frame_ms(browser, srv.url) for _ in range(args.loads)]
                print(f"page load to first live frame: {[round(ms) for ms, _ in loads]} ms "
                      f"({loads[-1][1]} vehicles in the frame)", flush=True)
                serve_cpu = cpu_share(srv.pid, args.seconds, "gcs serve --rate 2, 1 page open")
            with open(work / "watch.log", "wb") as log:
                watch = subprocess.Popen([sys.executable, "-m", "gcs.cli", "watch", "--interval", "0.5", *common],
                                         stdout=log, stderr=subprocess.STDOUT)
                try:
                    time.sleep(3.0)
                    watch_cpu = cpu_share(watch.pid, args.seconds, "gcs watch --interval 0.5")
                finally:
                    watch.terminate()
                    watch.wait(10)
            watch_saw = (work / "watch.log").read_text(errors="replace").count(f"fleet bench: {VEHICLES} vehicles")
            if not watch_saw:
                raise RuntimeError("the baseline gcs watch never saw the 16 vehicles: its numbers would mean nothing")
        finally:
            if browser is not None:
                quit_browser(browser)
            fleet.terminate()
            fleet.wait(10)
    ms = [m for m, _ in loads]
    result = {"vehicles": VEHICLES, "targets": TARGETS, "rate_hz": 2, "window_s": args.seconds,
              "first_frame_ms": {"median": round(statistics.median(ms), 1), "max": round(max(ms), 1), "samples": [round(m, 1) for m in ms]},
              "serve_cpu_share": round(serve_cpu, 4), "baseline_watch_cpu_share": round(watch_cpu, 4),
              "baseline_watch_tables_with_16_vehicles": watch_saw,
              "ratio_serve_to_watch": round(serve_cpu / watch_cpu, 2) if watch_cpu > 0 else None,
              "fleet": "synthetic (one process speaking the vehicle side over Zenoh for 16 vehicles)",
              "load_average_1min": {"before": round(load_before, 2), "after": round(os.getloadavg()[0], 2),
                                    "cores": os.cpu_count()}}
    print(f"\n{'measure':44s} {'value':>10s}")
    print(f"{'page load to first live frame, median':44s} {statistics.median(ms):8.0f} ms")
    print(f"{'page load to first live frame, worst':44s} {max(ms):8.0f} ms")
    print(f"{'gcs serve CPU, 16 x 200 at 2 Hz, 1 page':44s} {100 * serve_cpu:8.1f} %")
    print(f"{'baseline: gcs watch --interval 0.5 CPU':44s} {100 * watch_cpu:8.1f} %")
    print(f"{'ratio serve / watch':44s} {result['ratio_serve_to_watch']!s:>10s}")
    print(f"{'machine load average (1 min), before/after':44s} {load_before:5.1f}/{os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
