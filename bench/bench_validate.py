"""How fast malformed missions are refused; writes bench/results/validate.json.

Run: .venv/bin/python bench/bench_validate.py [--repeat 3]
For each malformed kind of tests/test_template_bounds.py: the median wall time of
the whole `gcs validate` process (the operator's experience, must stay under 2 s)
and of `load_mission` in process, each against the valid example mission measured
in the same run (the ratio).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from agentd.errors import MissionError  # noqa: E402
from agentd.model import load_mission  # noqa: E402
from tests.test_template_bounds import CORPUS, EXAMPLE  # noqa: E402

OUT = ROOT / "bench" / "results" / "validate.json"


def _process_s(path: Path) -> tuple[float, int]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "gcs.cli", "validate", str(path)], capture_output=True, timeout=120)
    return time.perf_counter() - start, done.returncode


def _load_s(path: Path) -> float:
    start = time.perf_counter()
    try:
        load_mission(path)
    except MissionError:
        pass
    return time.perf_counter() - start


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3, help="runs per kind (the median is reported)")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cases = {"valid example (baseline)": EXAMPLE.read_bytes(), **{k: v[0] for k, v in CORPUS.items()}}
        base_proc = base_load = 0.0
        print(f"{'kind':<34} {'exit':>4} {'gcs validate s':>14} {'ratio':>6} {'load_mission ms':>15} {'ratio':>6}")
        for i, (kind, data) in enumerate(cases.items()):
            path = Path(tmp) / f"case{i}.yaml"
            path.write_bytes(data)
            procs = [_process_s(path) for _ in range(args.repeat)]
            proc = statistics.median(t for t, _ in procs)
            load = statistics.median(_load_s(path) for _ in range(args.repeat))
            if i == 0:
                base_proc, base_load = proc, load
            row = {"kind": kind, "exit": procs[0][1], "process_s": round(proc, 3), "process_ratio": round(proc / base_proc, 2),
                   "load_ms": round(load * 1000, 2), "load_ratio": round(load / base_load, 3)}
            rows.append(row)
            print(f"{kind:<34} {row['exit']:>4} {proc:>14.2f} {row['process_ratio']:>6.2f} {load * 1000:>15.1f} "
                  f"{row['load_ratio']:>6.2f}", flush=True)
    worst = max(r["process_s"] for r in rows[1:])
    print(f"slowest refusal: {worst:.2f} s (limit 2 s)")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"python": sys.version.split()[0], "machine": platform.machine(),
                               "repeat": args.repeat, "slowest_refusal_s": worst, "cases": rows}, indent=2) + "\n")
    print(f"wrote {OUT}")
    return 0 if worst < 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
