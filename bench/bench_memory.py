"""Resident memory of a running agentd, against bare interpreters measured in the same run.

Each agentd flies a real ``sitl`` vehicle over MAVLink/UDP on 127.0.0.1 (10x
mission clock) with a preloaded mission, and listens on its own Zenoh
endpoint. Its VmRSS is sampled from /proc every 0.25 s for ``--seconds`` after
it logs ``agent.started`` (so the Problem is built and planning runs); the
table shows the last RSS, the peak, and PSS/USS from smaps_rollup (USS = the
private pages, what the process costs beyond the shared libraries). Baselines, same run, same sampling:
``python -c pass`` and ``python -c 'import zenoh, numpy, shapely'`` (what the
daemon cannot do without), every third-party library the daemon flies with
(those three, plus asyncio, the MAVLink dialect, Ed25519 signatures, YAML,
msgpack and PyVRP, which the patrol planner loads when it first plans: the
floor before any of the daemon's own code runs), plus the import of the
daemon's modules alone.

The breakdown: the daemon's imports one after another in one interpreter, then a
Zenoh session like the daemon's, VmRSS after each step (:data:`STEPS`); what a
daemon holds beyond their total is its run time (the mission's Problem, its
threads, its heaps). Each process row also shows the file-backed and anonymous
parts of its RSS and its thread count.

``--fleet N`` adds a row for a whole fleet on this machine: N sitl vehicles
and N daemons (every pair linked, vehicle keys on, :class:`sitl.fleet.Fleet`)
flying the last mission given; once every daemon sees the other N - 1 and
:data:`FLEET_SETTLE_S` more have passed (the patrol plan of N members built,
a status query answered), each daemon is sampled as above and the row holds
the means over the daemons (``rss_max_mb``: the largest). A Zenoh link, its
threads and the plan's members are what a single daemon does not have.

Target (issue 11): <= 60 MB with the example mission. Writes bench/results/memory.json.

    .venv/bin/python bench/bench_memory.py [--seconds 8] [--missions example,fleet16-200] [--fleet 16]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sitl.testing import SitlProcess

FLEET_SETTLE_S = 10.0  # after the fleet meshed, before its daemons are sampled

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
TARGET_MB = 60.0
BASELINES = {
    "python -c pass": "pass",
    "import zenoh, numpy, shapely": "import zenoh, numpy, shapely",
    "import the daemon's libraries": "import zenoh, numpy, shapely, asyncio, yaml, msgpack, "
                                     "pymavlink.dialects.v20.common, "
                                     "cryptography.hazmat.primitives.asymmetric.ed25519, pyvrp",
    "import the daemon's modules": "import agentd.daemon.agent, agentd.daemon.cli",
}


# Where the RSS goes: the daemon's imports one after another in one interpreter (so a module shared by two
# libraries counts for the first), then a Zenoh session like the daemon's; VmRSS after each step.
STEPS = (
    ("python", ""),
    ("asyncio (it imports ssl: OpenSSL)", "import asyncio"),
    ("yaml, msgpack", "import yaml, msgpack"),
    ("cryptography (Ed25519)", "import cryptography.hazmat.primitives.asymmetric.ed25519"),
    ("numpy", "import numpy"),
    ("shapely", "import shapely"),
    ("zenoh", "import zenoh"),
    ("pymavlink's common dialect", "import pymavlink.dialects.v20.common"),
    ("pyvrp (the patrol planner's tour solver)", "import pyvrp"),
    ("the daemon's modules", "import agentd.daemon.agent, agentd.daemon.cli"),
    ("a Zenoh session (peer, listening)",
     "from agentd.transport.zenoh_transport import make_config\n"
     "_session = zenoh.open(make_config(listen=['tcp/127.0.0.1:0']))\ntime.sleep(1.0)"),
)
_STEP_CODE = """
import json, re, sys, time
def _rss():
    with open('/proc/self/status') as f:
        return int(re.search(r'VmRSS:\\s+(\\d+)', f.read()).group(1))
for _name, _code in json.loads(sys.argv[1]):
    exec(_code)
    print(json.dumps([_name, _rss()]), flush=True)
"""


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now (for the daemon's Zenoh listener)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _kb(text: str, field: str) -> int:
    return int(re.search(rf"^{field}:\s+(\d+)", text, re.M).group(1))  # type: ignore[union-attr]


def memory_kb(pid: int) -> dict[str, int]:
    """VmRSS, VmHWM, PSS and USS (private pages: what this process alone costs) of ``pid`` in kB."""
    status = Path(f"/proc/{pid}/status").read_text()
    rollup = Path(f"/proc/{pid}/smaps_rollup").read_text()
    return {"rss": _kb(status, "VmRSS"), "hwm": _kb(status, "VmHWM"), "pss": _kb(rollup, "Pss"),
            "uss": _kb(rollup, "Private_Clean") + _kb(rollup, "Private_Dirty"),
            "anon": _kb(status, "RssAnon"), "file": _kb(status, "RssFile"), "threads": _kb(status, "Threads")}


def sample(proc: subprocess.Popen, seconds: float) -> dict[str, float]:
    """Last RSS (and its anonymous and file-backed parts), PSS, USS and thread count, and the peak RSS of ``proc``
    over ``seconds``, in MB."""
    last = {"rss": 0, "hwm": 0, "pss": 0, "uss": 0, "anon": 0, "file": 0, "threads": 0}
    peak = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end and proc.poll() is None:
        last = memory_kb(proc.pid)
        peak = max(peak, last["hwm"])
        time.sleep(0.25)
    if proc.poll() is not None:
        raise RuntimeError(f"process {proc.args!r} exited with {proc.returncode} while being measured")
    return {"rss_mb": last["rss"] / 1024, "peak_mb": peak / 1024, "pss_mb": last["pss"] / 1024,
            "uss_mb": last["uss"] / 1024, "anon_mb": last["anon"] / 1024, "file_mb": last["file"] / 1024,
            "threads": last["threads"]}


def breakdown() -> list[dict[str, float | str]]:
    """VmRSS after each of :data:`STEPS`, in one interpreter: ``total_mb`` and ``added_mb`` per step."""
    out = subprocess.run([sys.executable, "-c", _STEP_CODE, json.dumps(STEPS)], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120, check=True).stdout
    rows: list[dict[str, float | str]] = []
    before = 0.0
    for line in out.splitlines():
        name, kb = json.loads(line)
        rows.append({"step": name, "total_mb": kb / 1024, "added_mb": kb / 1024 - before})
        before = kb / 1024
    return rows


def baseline(code: str, seconds: float) -> dict[str, float]:
    """RSS of a bare interpreter that ran ``code`` and then waits."""
    proc = subprocess.Popen([sys.executable, "-c", f"{code}\nimport time\ntime.sleep(3600)"],
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        time.sleep(1.5)  # the imports
        return sample(proc, seconds)
    finally:
        proc.kill()
        proc.wait()


def daemon(mission: Path, seconds: float, workdir: Path) -> dict[str, float]:
    """RSS of ``agentd --id 1`` flying a sitl vehicle with ``mission`` preloaded."""
    log = workdir / f"agentd-{mission.stem}.log"
    with SitlProcess(1, "--mission", str(mission), "--speedup", "10", log_path=str(workdir / "sitl.log")) as sitl:
        argv = [sys.executable, "-m", "agentd.cli", "--id", "1", "--mission", str(mission),
                "--state-dir", str(workdir / f"state-{mission.stem}"), "--speedup", "10",
                "--mavlink", f"udpin:127.0.0.1:{sitl.onboard_port}", "--listen", f"tcp/127.0.0.1:{free_tcp_port()}"]
        with open(log, "wb") as err:
            proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, env={**os.environ, "PYTHONPATH": str(ROOT)})
        try:
            t0 = time.monotonic()
            while b"agent.started" not in log.read_bytes():
                if proc.poll() is not None or time.monotonic() - t0 > 120:
                    raise RuntimeError(f"agentd did not start; its log:\n{log.read_text()[-2000:]}")
                time.sleep(0.2)
            started = time.monotonic() - t0
            out = sample(proc, seconds)
            out["start_s"] = started
            return out
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def fleet(mission: Path, n: int, seconds: float, workdir: Path) -> dict[str, float]:
    """Each daemon's memory in an ``n``-vehicle fleet flying ``mission`` on this machine: means over the daemons."""
    import asyncio
    import statistics

    from sitl.fleet.launcher import Fleet, query_status

    with Fleet(mission=mission, workdir=workdir / f"fleet-{n}", vehicles=list(range(1, n + 1)), speedup=2.0) as f:
        t0 = time.monotonic()
        while True:
            status = asyncio.run(query_status(f, timeout=2.0))
            if len(status) == n and all(len(s.get("peers_alive", ())) >= n - 1 for s in status.values()):
                break
            exited = [v for v, proc in f.agents.items() if proc.poll() is not None]
            if exited or time.monotonic() - t0 > 300:
                raise RuntimeError(f"the {n}-vehicle fleet did not mesh (exited: {exited}); agentd-1's log:\n"
                                   f"{f.log('agentd-1')[-2000:]}")
            time.sleep(2.0)
        meshed = time.monotonic() - t0
        time.sleep(FLEET_SETTLE_S)
        asyncio.run(query_status(f, timeout=2.0))  # an operator's status query: the replies are the largest messages
        last: dict[int, dict[str, int]] = {}
        peak = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            exited = [v for v, proc in f.agents.items() if proc.poll() is not None]
            if exited:
                raise RuntimeError(f"agentd {exited} exited while being measured")
            last = {v: memory_kb(proc.pid) for v, proc in f.agents.items()}
            peak = max(peak, *(m["hwm"] for m in last.values()))
            time.sleep(0.5)
    rows = list(last.values())

    def mean(field: str) -> float:
        return statistics.mean(r[field] for r in rows) / 1024

    return {"rss_mb": mean("rss"), "peak_mb": peak / 1024, "pss_mb": mean("pss"), "uss_mb": mean("uss"),
            "anon_mb": mean("anon"), "file_mb": mean("file"), "threads": max(r["threads"] for r in rows),
            "rss_max_mb": max(r["rss"] for r in rows) / 1024, "daemons": len(rows), "meshed_s": meshed}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=8.0, help="sampling time per process")
    p.add_argument("--missions", default="example,fleet16-200", help="deploy/missions/<name>.yaml, comma-separated")
    p.add_argument("--fleet", type=int, default=0, metavar="N",
                   help="also measure the daemons of an N-vehicle fleet flying the last mission (0: not)")
    p.add_argument("--out", default=str(RESULTS / "memory.json"))
    args = p.parse_args(argv)
    missions = [ROOT / "deploy" / "missions" / f"{m}.yaml" for m in args.missions.split(",") if m]
    missing = [str(m) for m in missions if not m.is_file()]
    if missing or not 1 <= args.seconds <= 600:
        p.error(f"no mission file {', '.join(missing)}" if missing else "--seconds must be in 1..600")
    if args.fleet and not (missions and 2 <= args.fleet <= 64):
        p.error("--fleet needs a mission and 2..64 vehicles")
    rows: dict[str, dict[str, float]] = {}
    for name, code in BASELINES.items():
        rows[name] = baseline(code, args.seconds)
        print(f"  {name}: {rows[name]['rss_mb']:.1f} MB", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for m in missions:
            rows[f"agentd, {m.stem}"] = daemon(m, args.seconds, Path(tmp))
            print(f"  agentd, {m.stem}: {rows[f'agentd, {m.stem}']['rss_mb']:.1f} MB", flush=True)
        if args.fleet:
            name = f"agentd x{args.fleet} fleet, {missions[-1].stem}"
            rows[name] = fleet(missions[-1], args.fleet, args.seconds, Path(tmp))
            print(f"  {name}: {rows[name]['rss_mb']:.1f} MB per daemon (largest {rows[name]['rss_max_mb']:.1f}; "
                  f"meshed after {rows[name]['meshed_s']:.0f} s)", flush=True)
    steps = breakdown()
    base = rows["import zenoh, numpy, shapely"]["rss_mb"]
    base_uss = rows["import zenoh, numpy, shapely"]["uss_mb"]
    print(f"\n{'process':36s} {'RSS MB':>8s} {'peak MB':>8s} {'x imports':>10s} {'PSS MB':>8s} {'USS MB':>8s} "
          f"{'x imports':>10s} {'anon MB':>8s} {'file MB':>8s} {'threads':>8s}")
    for name, r in rows.items():
        r["ratio_to_imports"] = r["rss_mb"] / base
        r["uss_ratio_to_imports"] = r["uss_mb"] / base_uss
        print(f"{name:36s} {r['rss_mb']:8.1f} {r['peak_mb']:8.1f} {r['ratio_to_imports']:10.2f} {r['pss_mb']:8.1f} "
              f"{r['uss_mb']:8.1f} {r['uss_ratio_to_imports']:10.2f} {r['anon_mb']:8.1f} {r['file_mb']:8.1f} "
              f"{r['threads']:8d}")
    print("RSS counts every shared-library page the process touched (zenoh's own library is about 12 MB of it);\n"
          "USS counts only the pages no other process shares: the daemon's own cost. file = RSS of mapped files\n"
          "(the libraries' code), anon = the heaps, Python's objects and the thread stacks.")
    for name, r in rows.items():
        if "daemons" in r:
            print(f"{name}: means over its {r['daemons']:.0f} daemons (peak, threads: the largest; "
                  f"the largest RSS {r['rss_max_mb']:.1f} MB)")
    print(f"\nwhere the daemon's RSS goes (its imports in its order in one interpreter, each step's VmRSS):\n"
          f"{'step':44s} {'+MB':>7s} {'total MB':>9s}")
    for st in steps:
        print(f"{st['step']:44s} {st['added_mb']:7.1f} {st['total_mb']:9.1f}")
    floor = float(steps[-1]["total_mb"])
    for m in missions:
        r = rows[f"agentd, {m.stem}"]
        r["run_time_mb"] = r["rss_mb"] - floor
        print(f"{'agentd, ' + m.stem + ': at run time':44s} {r['run_time_mb']:7.1f} {r['rss_mb']:9.1f}")
    print("(at run time: the daemon's RSS beyond the steps' total: its mission's Problem, its threads, its heaps)")
    example = rows.get("agentd, example")
    verdict = "n/a" if example is None else ("PASS" if example["rss_mb"] <= TARGET_MB else "FAIL")
    print(f"\nagentd with the example mission: target <= {TARGET_MB:.0f} MB: {verdict} "
          f"(issue 11 measured 91-107 MB before)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"bench": "memory", "seconds": args.seconds, "rows": rows, "breakdown": steps,
                               "target": {"rss_mb": TARGET_MB, "verdict": verdict},
                               "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                                           "load_avg": os.getloadavg()}}, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
