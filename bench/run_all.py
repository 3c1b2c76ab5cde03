"""Run every benchmark in bench/ (each ``bench_*.py``), one after the other, and summarize.

Each bench is its own process (so one's heap and threads cannot skew the
next), prints its own human-readable numbers and writes its JSON under
bench/results/. This runner streams their output and ends with one line per
bench (exit status, wall time, the JSON it wrote) and the table of issue 11's
figures side by side with the numbers the issue measured (bench/summary.py).

Two profiles. ``quick`` (the default, ``make bench``) passes each bench the
smaller arguments in ``QUICK`` below, so that all of them fit in the 10-minute
budget of issue 11 on a 2-core machine and every row of the figures table is
still filled; ``--full`` (``make bench-full``) runs each bench at its own
defaults, the sizes the benches document. A figure whose quick form measures
less than the full one (fewer seconds of sampling, fewer sizes, fewer runs)
says so under the table; the figure the issue defines by its size (the
150-run experiment, the 16 x 200 set-up and 1000-step run) is measured at that
size in both profiles. Every JSON a bench writes is stamped with the profile
and the arguments that produced it.

    .venv/bin/python bench/run_all.py                  # every bench, quick
    .venv/bin/python bench/run_all.py --full           # every bench at its default size (about 40 min)
    .venv/bin/python bench/run_all.py --only planner   # just bench_planner.py (repeatable)
    .venv/bin/python bench/run_all.py --list           # the benches and their quick arguments
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

sys.path.insert(0, str(Path(__file__).resolve().parent))
from summary import table as figures_table  # noqa: E402  (bench/ is a folder of scripts, not a package)

BENCH = Path(__file__).resolve().parent
BUDGET_S = 600.0  # issue 11: "make bench runs them all in under 10 minutes"
HEARTBEAT_S = 5.0  # a runner line after this long without a line from the bench


@dataclass(frozen=True)
class Quick:
    """A bench's quick form: its arguments, and what it then measures less than at its defaults ("" = nothing)."""

    args: tuple[str, ...]
    smaller: str


# Every bench has an entry (tests/test_bench_runner.py checks it): a new bench without one would run at its
# full size in `make bench` and break the budget unnoticed. Each `smaller` is printed under the figures table.
QUICK: dict[str, Quick] = {
    "catchup": Quick(("--trials", "1"), "1 trial (full: 3)"),
    "experiment": Quick(("--planners-only",), ""),  # the figure itself: 150 runs, both planners, 2 workers;
    # what is skipped is the second timing of all four strategies, which no summary row reads
    "field_links": Quick(("--conditions", "clean,delay50", "--seconds", "10", "--warmup", "6"),
                         "conditions clean and delay50 only, 10 s windows after 6 s (full: 10 conditions, 45 s after "
                         "10 s): a handful of observations each, a smoke run whose ratio is noise"),
    "identity": Quick(("--n", "1000", "--seconds", "10", "--rounds", "1"),
                      "1000 messages per block, one 10 s fleet run per condition (full: 2000, two 25 s runs)"),
    "memory": Quick(("--seconds", "4"), "4 s of RSS sampling per process (full: 8 s)"),
    "negotiation": Quick(("--sizes", "4,16"), "no 8-daemon fleet (full: 4, 8, 16); the 4 and 16 the rows read "
                                              "are flown as in full (25 s each, 1000 raw round trips)"),
    "piecewise": Quick((), ""),  # piecewise, planner, planning_curve: about 10 s each at full size
    "planner": Quick((), ""),
    "planning_curve": Quick((), ""),
    "quality": Quick(("--runs", "4", "--dynamic-runs", "2"), "4 runs per static, 2 per dynamic scenario (full: 150, 50)"),
    "scale": Quick(("--full-baseline",), ""),  # the size (16 x 200, 1000 steps) in both profiles, both with
    # the one-at-a-time set-up of all 200 targets, which a summary row reads (FULL_ARGS)
    "serve": Quick(("--seconds", "8", "--loads", "2"), "8 s CPU windows, 2 page loads (full: 20 s, 5)"),
    "sitl_fleet": Quick(("--seconds", "8"), "8 s window (full: 20 s)"),
    "timing_exact": Quick((), ""),
    "transport": Quick((), ""),  # 25 s at full size
    "validate": Quick(("--repeat", "1"), "1 run per kind (full: median of 3)"),
    "vehicle_footprint": Quick(("--runs", "3"), "median of 3 fresh processes (full: 7)"),
    "verify": Quick((), ""),
}
FULL_ARGS: dict[str, tuple[str, ...]] = {
    "scale": ("--full-baseline",),  # the row "one leg at a time, same run" is only measured with it
}


def discover(bench: Path = BENCH) -> dict[str, Path]:
    """Short name (``planner`` for ``bench_planner.py``) to script, sorted by name."""
    return {p.stem.removeprefix("bench_"): p for p in sorted(bench.glob("bench_*.py"))}


def _name(text: str) -> str:
    return Path(text).stem.removeprefix("bench_") if text.endswith(".py") else text.removeprefix("bench_")


def bench_args(name: str, profile: str) -> tuple[tuple[str, ...], str]:
    """The arguments ``name`` runs with in ``profile``, and what that form measures less than the full one."""
    if profile == "full":
        return FULL_ARGS.get(name, ()), ""
    q = QUICK.get(name)
    if q is None:  # a bench this table does not know yet runs at its defaults, and says so
        return (), "no quick form: ran at its full size"
    return q.args, q.smaller


def stamp(path: Path, profile: str, args: tuple[str, ...], smaller: str) -> bool:
    """Record in a JSON result which profile and arguments produced it (False: not a JSON object, left alone)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(data, dict):
        return False
    for key in ("profile", "profile_args", "profile_smaller"):
        data.pop(key, None)
    data = {"profile": profile, "profile_args": list(args), "profile_smaller": smaller, **data}
    path.write_text(json.dumps(data, indent=1) + "\n")
    return True


def _pump(stream: TextIO, lines: queue.Queue) -> None:
    for line in stream:
        lines.put(line)
    lines.put(None)


def run_one(name: str, argv: list[str], *, cwd: Path, total_before: float, budget: float,
            heartbeat: float = HEARTBEAT_S, out: TextIO | None = None) -> tuple[int, float]:
    """Run one bench, streaming its output, with a runner line after each ``heartbeat`` s of silence; (rc, wall s)."""
    out = out if out is not None else sys.stdout
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # through a pipe, a bench's prints would otherwise come in blocks
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            errors="replace", bufsize=1)
    lines: queue.Queue = queue.Queue()
    assert proc.stdout is not None
    threading.Thread(target=_pump, args=(proc.stdout, lines), daemon=True).start()
    last = t0
    try:
        while True:
            try:
                line = lines.get(timeout=max(0.05, heartbeat - (time.perf_counter() - last)))
            except queue.Empty:
                now = time.perf_counter()
                if now - last >= heartbeat:
                    print(f"[run_all] {name}: running {now - t0:.0f} s; total {total_before + now - t0:.0f} s "
                          f"of the {budget:.0f} s budget", file=out, flush=True)
                    last = now
                continue
            if line is None:
                break
            out.write(line)
            out.flush()
            last = time.perf_counter()
        rc = proc.wait()
    except KeyboardInterrupt:
        # Ctrl-C reached the bench too (same process group): let it stop its fleet and remove its network
        # namespaces itself before it is terminated (killed at once, it leaves its sitl/agentd processes behind)
        for stop in (None, proc.terminate, proc.kill):
            if stop is not None:
                stop()
            try:
                proc.wait(30 if stop is None else 10)
                break
            except subprocess.TimeoutExpired:
                continue
        raise
    return rc, time.perf_counter() - t0


def main(argv: list[str] | None = None, *, bench: Path = BENCH, heartbeat: float = HEARTBEAT_S) -> int:
    p = argparse.ArgumentParser(description="Run the benchmarks in bench/ (quick by default: make bench).")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="run only this bench (planner, bench_planner or bench_planner.py); repeatable")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--full", dest="profile", action="store_const", const="full", default="quick",
                      help="each bench at its default size (make bench-full; well over the 10-minute budget)")
    size.add_argument("--quick", dest="profile", action="store_const", const="quick",
                      help="each bench with its quick arguments (the default; make bench)")
    p.add_argument("--budget", type=float, default=BUDGET_S, metavar="S",
                   help=f"wall-time budget to report against, seconds (default {BUDGET_S:.0f}, issue 11)")
    p.add_argument("--list", action="store_true", help="list the benches with the arguments of the profile, and exit")
    args = p.parse_args(argv)
    if not args.budget > 0:
        p.error("--budget must be > 0")
    benches = discover(bench)
    if args.list:
        for name, path in benches.items():
            extra, _ = bench_args(name, args.profile)
            print(f"{name:20s} {path.relative_to(bench.parent)} {' '.join(extra)}".rstrip())
        return 0
    wanted = [_name(o) for o in args.only]
    unknown = [w for w in wanted if w not in benches]
    if unknown:
        print(f"run_all: no bench named {', '.join(unknown)}; known: {', '.join(benches)}", file=sys.stderr)
        return 2
    chosen = {n: benches[n] for n in (wanted or benches)}
    results = bench / "results"
    results.mkdir(exist_ok=True)
    print(f"run_all: {len(chosen)} bench(es), profile {args.profile}, budget {args.budget:.0f} s", flush=True)
    summary: list[tuple[str, int | None, float, list[str]]] = []
    total = 0.0
    interrupted = False
    for name, path in chosen.items():
        extra, smaller = bench_args(name, args.profile)
        print(f"\n===== {name} ({path.name} {' '.join(extra)}".rstrip() + ") =====", flush=True)
        before = {f: f.stat().st_mtime_ns for f in results.glob("*.json")}
        t0 = time.perf_counter()
        try:
            rc, wall = run_one(name, [sys.executable, str(path), *extra], cwd=bench.parent, total_before=total,
                               budget=args.budget, heartbeat=heartbeat)
        except KeyboardInterrupt:
            wall = time.perf_counter() - t0
            total += wall
            summary.append((name, None, wall, []))
            interrupted = True
            break
        total += wall
        written = [f.name for f in sorted(results.glob("*.json")) if before.get(f) != f.stat().st_mtime_ns]
        for f in written:
            stamp(results / f, args.profile, extra, smaller)
        summary.append((name, rc, wall, written))
        over = " (over budget)" if total > args.budget else ""
        print(f"[run_all] {name}: {'ok' if rc == 0 else f'exit {rc}'} in {wall:.1f} s; "
              f"total {total:.0f} s of the {args.budget:.0f} s budget{over}", flush=True)
    print(f"\n===== summary (profile {args.profile}) =====")
    for name, rc, wall, written in summary:
        status = "interrupted" if rc is None else "ok" if rc == 0 else f"FAILED (exit {rc})"
        print(f"{name:20s} {status:18s} {wall:7.1f} s  {', '.join(written) or '(no JSON written)'}")
    verdict = (f"OVER the {args.budget:.0f} s budget by {total - args.budget:.0f} s" if total > args.budget
               else f"within the {args.budget:.0f} s budget")
    print(f"total {total:.1f} s: {verdict}\n")
    for line in figures_table({f for *_, written in summary for f in written}, results=results):
        print(line)
    if interrupted:
        return 130
    return 0 if all(rc == 0 for _, rc, _, _ in summary) else 1


if __name__ == "__main__":
    sys.exit(main())
