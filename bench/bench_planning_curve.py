"""Planning call against the number of targets (20 / 50 / 100 / 200): a curve, PNG + JSON.

For each size, section 5.3-style missions (targets U(0,40)^2, 4 vehicles, the
paper's rates and window) are flown by DSA in the batch simulator for
``--horizon`` steps, and every micro planning call the run issues is timed as
issued (CPU time of this thread, so the shared machine's other processes do
not count; wall time too). The 20-target row is the baseline of the same run:
the table gives each size's p99 relative to it, and relative to the Planning
budget the daemon runs with by default (``--budget-ms``).

Writes bench/results/planning_curve.json and planning_curve.png.

    .venv/bin/python bench/bench_planning_curve.py [--sizes 20,50,100,200] [--horizon 120] [--seeds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from agentd.model.problem import FreeSpace, Problem
from agentd.planning import micro
from agentd.planning.micro import PlanRequest
from sitl.batch import simulator
from sitl.batch.scenarios import paper_mission
from machine import machine  # bench/machine.py (bench/ is a folder of scripts)

RESULTS = Path(__file__).resolve().parent / "results"


def calls_for(n_targets: int, seeds: range, horizon: int) -> tuple[list[float], list[float], list[int]]:
    """CPU ms, wall ms and candidate count of every planning call DSA makes on ``n_targets``."""
    cpu: list[float] = []
    wall: list[float] = []
    sizes: list[int] = []

    def timing(problem: Problem, request: PlanRequest):
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        out = micro.best_plan(problem, request)
        wall.append((time.perf_counter_ns() - w0) / 1e6)
        cpu.append((time.thread_time_ns() - c0) / 1e6)
        sizes.append(len(request.candidates))
        return out

    saved = simulator.best_plan
    simulator.best_plan = timing  # a wrapper, same results
    try:
        for seed in seeds:
            problem = Problem(paper_mission(seed, n_targets=n_targets), FreeSpace())
            simulator.simulate(problem, simulator.DsaStrategy(problem, seed), horizon)
    finally:
        simulator.best_plan = saved
    return cpu, wall, sizes


def plot(rows: dict[int, dict], path: Path) -> None:
    """p50 and p99 CPU ms against targets, log-log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    n = sorted(rows)
    fig, ax = plt.subplots(figsize=(6, 4))
    for key, style in (("cpu_p50_ms", "o-"), ("cpu_p99_ms", "s-")):
        ax.plot(n, [rows[k][key] for k in n], style, label=key.replace("cpu_", "").replace("_ms", ""))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(n, [str(k) for k in n])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("targets")
    ax.set_ylabel("one planning call, CPU ms")
    ax.set_title("micro planner (max_expansions 48), DSA in flight")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="20,50,100,200", help="target counts, comma-separated")
    p.add_argument("--horizon", type=int, default=120, help="steps of each sampling run")
    p.add_argument("--seeds", type=int, default=2, help="seeded runs per size")
    p.add_argument("--budget-ms", type=float, default=200.0,
                   help="the Planning budget to compare with, ms (default: the one SPIN verifies for agentd's default "
                        "deadline and budgets, logged at start as timing.planning_budget)")
    p.add_argument("--out", default=str(RESULTS / "planning_curve.json"))
    args = p.parse_args(argv)
    try:
        sizes = sorted({int(s) for s in args.sizes.split(",") if s})
    except ValueError:
        p.error(f"--sizes must be integers, got {args.sizes!r}")
    if not sizes or any(not 2 <= s <= 500 for s in sizes) or not 1 <= args.horizon <= 10_000 or args.seeds < 1:
        p.error("--sizes in 2..500, --horizon in 1..10000, --seeds >= 1")
    load_before = os.getloadavg()
    rows: dict[int, dict] = {}
    for n in sizes:
        cpu, wall, cands = calls_for(n, range(args.seeds), args.horizon)
        a, w = np.asarray(cpu), np.asarray(wall)
        rows[n] = {"calls": int(a.size), "mean_candidates": float(np.mean(cands)),
                   "cpu_p50_ms": float(np.percentile(a, 50)), "cpu_p99_ms": float(np.percentile(a, 99)),
                   "wall_p50_ms": float(np.percentile(w, 50)), "wall_p99_ms": float(np.percentile(w, 99))}
        print(f"  {n} targets: {a.size} calls", flush=True)
    base = rows[sizes[0]]["cpu_p99_ms"]
    print(f"\n{'targets':>8s} {'calls':>6s} {'cands':>6s} {'cpu p50':>8s} {'cpu p99':>8s} {'x ' + str(sizes[0]):>7s} "
          f"{'wall p99':>9s} {'budget/p99':>11s}")
    for n, r in rows.items():
        r["p99_ratio_to_smallest"] = r["cpu_p99_ms"] / base
        r["budget_over_cpu_p99"] = args.budget_ms / r["cpu_p99_ms"]
        print(f"{n:8d} {r['calls']:6d} {r['mean_candidates']:6.1f} {r['cpu_p50_ms']:8.3f} {r['cpu_p99_ms']:8.3f} "
              f"{r['p99_ratio_to_smallest']:7.2f} {r['wall_p99_ms']:9.3f} {r['budget_over_cpu_p99']:11.1f}")
    print("budget/p99: the verified Planning budget over the CPU p99 (wall time on a loaded shared machine\n"
          "adds the waits for a core; on an idle one the two agree)")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    png = out.with_suffix(".png")
    plot(rows, png)
    out.write_text(json.dumps({"bench": "planning_curve", "horizon": args.horizon, "seeds": args.seeds,
                               "budget_ms": args.budget_ms, "rows": {str(k): v for k, v in rows.items()},
                               "machine": machine(load_before)},
                              indent=1) + "\n")
    print(f"load average {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after; wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
