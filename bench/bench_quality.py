"""Plan quality: every strategy on every scenario of issue 9, against the repaired TSP loop, in one table.

Scenarios: the static ``paper-5.3``, ``priority`` (3 of 20 targets at 10x
P_E) and ``clustered`` (4 far-apart clusters), then the four dynamic presets
(``lost``: a vehicle lost at 30% of the horizon; ``added``: 25% more targets
at 40%; ``zone``: a no-fly band across the tour at 30%; ``swap``: priorities
swapped at 50%) on the ``priority`` and ``paper-5.3`` bases. Strategies: every
name in ``sitl.batch.experiment.STRATEGIES``, so a new one appears by itself. Runs
``i`` use seed ``seed + i`` for every strategy (``sitl.batch.experiment``). The
table gives mean ECI (± Student-t 95%), idle_worst and t_exp, each strategy's
mean ECI over the cycle's, and whether that ratio meets the issue's target
for the scenario. Writes bench/results/quality.json.

    .venv/bin/python bench/bench_quality.py [--runs 150] [--dynamic-runs 50] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from sitl.batch.experiment import STRATEGIES, ExperimentConfig, run_experiment
from sitl.batch.progress import Progress
from sitl.batch.summary import eci_ratios
from machine import machine  # bench/machine.py (bench/ is a folder of scripts)

RESULTS = Path(__file__).resolve().parent / "results"
STATIC = ("paper-5.3", "priority", "clustered")
DYNAMIC = tuple(f"{base}+{preset}" for base in ("priority", "paper-5.3") for preset in ("lost", "added", "zone", "swap"))
# the bar for the default planner: its mean ECI at most this fraction of the (repaired) cycle's
TARGET = {"paper-5.3": 1.0, "priority": 0.85, "clustered": 0.5, **{name: 0.9 for name in DYNAMIC}}


def _cell(d: dict, fmt: str, ci: bool = True) -> str:
    if d["mean"] is None:
        return "—"
    return f"{d['mean']:{fmt}} ± {d['ci95']:{fmt}}" if ci and d["ci95"] is not None else f"{d['mean']:{fmt}}"


def table(entries: list[dict]) -> str:
    """One row per strategy per scenario: mean ECI, idle_worst, t_exp, the ratio to the cycle and the target."""
    header = ["scenario", "runs", "strategy", "mean ECI", "idle_worst", "t_exp", "ECI / cycle", "target"]
    rows = []
    for e in entries:
        ratios = eci_ratios(e["strategies"])
        name = e["config"]["scenario"]
        for i, (strategy, s) in enumerate(e["strategies"].items()):
            ratio = ratios[strategy]
            meets = "" if ratio is None or strategy == "tsp-cycle" else ("yes" if ratio <= TARGET[name] else "no")
            rows.append([name if i == 0 else "", str(e["config"]["runs"]) if i == 0 else "", strategy,
                         _cell(s["eci_mean"], ".4f"), _cell(s["idle_worst"], ".1f"), _cell(s["t_exp"], ".1f"),
                         "—" if ratio is None else f"{ratio:.3f}",
                         f"<= {TARGET[name]:.2f}: {meets}" if meets else ""])
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(c.ljust(w) if i < 3 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))  # noqa: E731
    return "\n".join([line(header), "  ".join("-" * w for w in widths), *(line(r) for r in rows)])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=150, help="runs of each static scenario (default 150)")
    p.add_argument("--dynamic-runs", type=int, default=50, help="runs of each dynamic scenario (default 50)")
    p.add_argument("--horizon", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--strategies", default=",".join(STRATEGIES), help="comma-separated (default: every registered one)")
    p.add_argument("--only", action="append", default=[], metavar="SCENARIO",
                   help=f"run only this scenario (repeatable); known: {', '.join(STATIC + DYNAMIC)}")
    p.add_argument("--out", default=str(RESULTS / "quality.json"))
    args = p.parse_args(argv)
    strategies = tuple(dict.fromkeys(s.strip() for s in args.strategies.split(",") if s.strip()))
    unknown = [s for s in strategies if s not in STRATEGIES] + [s for s in args.only if s not in TARGET]
    if unknown or not strategies or min(args.runs, args.dynamic_runs, args.horizon, args.workers) < 1:
        print(f"bench_quality: bad arguments {unknown or ''}; strategies: {', '.join(STRATEGIES)}; "
              f"scenarios: {', '.join(TARGET)}; counts must be >= 1", file=sys.stderr)
        return 2
    if "tsp-cycle" not in strategies:
        strategies += ("tsp-cycle",)  # the reference every ratio is taken against
    chosen = [n for n in (*STATIC, *DYNAMIC) if not args.only or n in args.only]
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    entries = []
    for name in chosen:
        runs = args.runs if name in STATIC else args.dynamic_runs
        config = ExperimentConfig(scenario=name, runs=runs, horizon=args.horizon, seed=args.seed, strategies=strategies)
        progress = Progress(runs, label=name)
        result, _ = run_experiment(config, workers=args.workers, progress=progress)
        progress.close()
        entries.append(result)
    wall = time.perf_counter() - t0
    print(f"plan quality: {args.horizon} steps per run, seeds {args.seed}.., mean ± Student-t 95% half-width; "
          "ECI / cycle: mean ECI over the (repaired) TSP cycle's; target: the issue's bar for the default planner\n")
    print(table(entries))
    print(f"\nwall {wall:.1f} s on {args.workers} worker(s); load average before {load_before[0]:.2f}, "
          f"after {os.getloadavg()[0]:.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = {e["config"]["scenario"]: {
        "runs": e["config"]["runs"], "schedule": e["config"]["schedule"], "target_ratio": TARGET[e["config"]["scenario"]],
        "strategies": {n: {"eci_mean": s["eci_mean"], "idle_worst": s["idle_worst"], "t_exp": s["t_exp"],
                           "eci_worst": s["eci_worst"], "uncovered_runs": s["uncovered_runs"],
                           "sim_seconds_per_run": s["sim_seconds_per_run"]["mean"],
                           "eci_over_cycle": eci_ratios(e["strategies"])[n]} for n, s in e["strategies"].items()},
        "efficiency": e["efficiency"]} for e in entries}
    out.write_text(json.dumps({
        "bench": "quality",
        "config": {"runs": args.runs, "dynamic_runs": args.dynamic_runs, "horizon": args.horizon, "seed": args.seed,
                   "workers": args.workers, "strategies": list(strategies)},
        "scenarios": summary,
        "wall_s": wall,
        "machine": machine(load_before),
    }, indent=1, allow_nan=False) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
