"""Run every benchmark in bench/ (each ``bench_*.py``), one after the other, and summarize.

Each bench is its own process (so one's heap and threads cannot skew the
next), prints its own human-readable numbers and writes its JSON under
bench/results/. This runner streams their output and ends with one line per
bench (exit status, wall time, the JSON it wrote) and the table of issue 11's
figures side by side with the numbers the issue measured (bench/summary.py).

    .venv/bin/python bench/run_all.py                  # every bench
    .venv/bin/python bench/run_all.py --only planner   # just bench_planner.py (repeatable)
    .venv/bin/python bench/run_all.py --list
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from summary import table as figures_table  # noqa: E402  (bench/ is a folder of scripts, not a package)

BENCH = Path(__file__).resolve().parent
RESULTS = BENCH / "results"


def discover() -> dict[str, Path]:
    """Short name (``planner`` for ``bench_planner.py``) to script, sorted by name."""
    return {p.stem.removeprefix("bench_"): p for p in sorted(BENCH.glob("bench_*.py"))}


def _name(text: str) -> str:
    return Path(text).stem.removeprefix("bench_") if text.endswith(".py") else text.removeprefix("bench_")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Run the benchmarks in bench/.")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="run only this bench (planner, bench_planner or bench_planner.py); repeatable")
    p.add_argument("--list", action="store_true", help="list the benches and exit")
    args = p.parse_args(argv)
    benches = discover()
    if args.list:
        for name, path in benches.items():
            print(f"{name:20s} {path.relative_to(BENCH.parent)}")
        return 0
    wanted = [_name(o) for o in args.only]
    unknown = [w for w in wanted if w not in benches]
    if unknown:
        print(f"run_all: no bench named {', '.join(unknown)}; known: {', '.join(benches)}", file=sys.stderr)
        return 2
    chosen = {n: benches[n] for n in (wanted or benches)}
    RESULTS.mkdir(exist_ok=True)
    summary = []
    for name, path in chosen.items():
        print(f"\n===== {name} ({path.name}) =====", flush=True)
        before = {f: f.stat().st_mtime for f in RESULTS.glob("*.json")}
        t0 = time.perf_counter()
        rc = subprocess.call([sys.executable, str(path)], cwd=BENCH.parent)
        wall = time.perf_counter() - t0
        written = [f.name for f in sorted(RESULTS.glob("*.json")) if before.get(f) != f.stat().st_mtime]
        summary.append((name, rc, wall, written))
    print("\n===== summary =====")
    for name, rc, wall, written in summary:
        status = "ok" if rc == 0 else f"FAILED (exit {rc})"
        print(f"{name:20s} {status:18s} {wall:7.1f} s  {', '.join(written) or '(no JSON written)'}")
    print(f"total {sum(w for _, _, w, _ in summary):.1f} s\n")
    for line in figures_table({f for *_, written in summary for f in written}):
        print(line)
    return 0 if all(rc == 0 for _, rc, _, _ in summary) else 1


if __name__ == "__main__":
    sys.exit(main())
