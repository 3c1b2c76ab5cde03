"""What a vehicle install costs against the full development install; writes bench/results/vehicle_footprint.json.

Run: .venv/bin/python bench/bench_vehicle_footprint.py [--runs 7]

Both sides are measured in this run on this machine. The vehicle side is the
interpreter of tests/test_vehicle_install.py (``python -I -S`` with only agentd
and the distributions of ``[project.dependencies]``); the baseline is this
environment with every extra. Rows: installed size of the distributions,
``agentd --help`` wall time, and importing every agentd module (wall time and
the child's peak RSS), each the median of ``--runs`` fresh processes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path
from typing import Any

from agentd.testing import VehicleEnvironment, vehicle_distributions, vehicle_environment

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "bench" / "results" / "vehicle_footprint.json"
ENTRY = "agentd.cli:main"


def installed_mb(extras: tuple[str, ...]) -> dict[str, float]:
    """Megabytes on disk of each distribution the core dependencies plus ``extras`` need, transitively."""
    sizes: dict[str, float] = {}
    for name, dist in vehicle_distributions(ROOT / "pyproject.toml", extras).items():
        total = 0
        for f in dist.files or ():
            path = Path(str(dist.locate_file(f)))
            if path.is_file():
                total += path.stat().st_size
        sizes[name] = round(total / 1e6, 1)
    return dict(sorted(sizes.items(), key=lambda kv: -kv[1]))


def timed(argv: list[str]) -> tuple[float, float]:
    """(wall seconds, peak RSS in MB) of one child process, which must succeed."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{argv[-1]} failed: {proc.stderr.read().decode() if proc.stderr else ''}")
    return wall, usage.ru_maxrss / 1024  # Linux: kilobytes


def median_of(runs: int, argv: list[str], label: str) -> dict[str, float]:
    """Median wall time and peak RSS over ``runs`` fresh processes, printing progress."""
    walls, rss = [], []
    for i in range(runs):
        w, r = timed(argv)
        walls.append(w)
        rss.append(r)
        print(f"  {label}: run {i + 1}/{runs} {w * 1000:.0f} ms, {r:.0f} MB", flush=True)
    return {"wall_ms": round(statistics.median(walls) * 1000, 1), "peak_rss_mb": round(statistics.median(rss), 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=7, help="fresh processes per measurement (median), 1..50")
    args = p.parse_args(argv)
    if not 1 <= args.runs <= 50:
        p.error(f"--runs must be in 1..50, got {args.runs}")
    with tempfile.TemporaryDirectory(prefix="vehicle-footprint-") as tmp:
        vehicle = vehicle_environment(ROOT, Path(tmp))
        full = VehicleEnvironment(project=ROOT, site=Path(sysconfig.get_paths()["purelib"]), isolated=False)
        print("installed size ...", flush=True)
        v_sizes, f_sizes = installed_mb(()), installed_mb(("gcs", "sim", "test"))
        rows: list[dict[str, Any]] = [{"what": "installed distributions (MB)", "vehicle": round(sum(v_sizes.values()), 1),
                                       "full": round(sum(f_sizes.values()), 1)}]
        for what, call in (("agentd --help", (ENTRY, "agentd", "--help")), ("import every agentd module", ("imports",))):
            print(f"{what} ...", flush=True)
            v = median_of(args.runs, vehicle.argv(*call), "vehicle")
            f = median_of(args.runs, full.argv(*call), "full")
            rows.append({"what": f"{what}: wall (ms)", "vehicle": v["wall_ms"], "full": f["wall_ms"]})
            rows.append({"what": f"{what}: peak RSS (MB)", "vehicle": v["peak_rss_mb"], "full": f["peak_rss_mb"]})
    for row in rows:
        row["ratio"] = round(row["vehicle"] / row["full"], 3) if row["full"] else None
    print(f"\n{'measurement':<44} {'vehicle':>9} {'full':>9} {'ratio':>7}")
    for row in rows:
        print(f"{row['what']:<44} {row['vehicle']:>9} {row['full']:>9} {row['ratio']:>7}")
    print(f"\n{len(v_sizes)} distributions on the vehicle (MB): "
          + ", ".join(f"{n} {mb:g}" for n, mb in v_sizes.items()))
    print(f"only in the full install ({len(f_sizes) - len(v_sizes)}, MB): "
          + ", ".join(f"{n} {mb:g}" for n, mb in f_sizes.items() if n not in v_sizes))
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"python": sys.version.split()[0], "machine": platform.machine(), "runs": args.runs,
                               "rows": rows, "vehicle_mb": v_sizes, "full_mb": f_sizes}, indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
