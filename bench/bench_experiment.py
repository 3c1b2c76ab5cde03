"""Wall time of the whole section 5.3 experiment (150 runs x 1000 steps) on this machine.

Two timings, both through ``sitl.batch.experiment.run_experiment`` (the code behind
``sitl experiment paper-5.3``): the experiment the issue asks for (both
planners, decentralized + centralized), then all four strategies (with the
TSP-cycle and greedy baselines). Target (issue 11): both planners in at most
20 s on 2 workers (the first target was 120 s). Wall seconds and CPU seconds
(this process and its pool's workers) are both reported: on a shared machine
the CPU is what the code costs. Writes bench/results/experiment.json.

    .venv/bin/python bench/bench_experiment.py [--runs 150] [--horizon 1000] [--workers 2]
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
from machine import machine  # bench/machine.py (bench/ is a folder of scripts)

RESULTS = Path(__file__).resolve().parent / "results"
TARGET_S = 20.0


def timed(label: str, config: ExperimentConfig, workers: int) -> dict:
    """Run ``config`` once; wall time, CPU time per strategy and the headline numbers."""
    progress = Progress(config.runs, label=label)
    cpu0, before = time.process_time(), os.times()
    result, _ = run_experiment(config, workers=workers, progress=progress)
    after = os.times()
    progress.close()
    t = result["timing"]
    # the pool's workers are joined when it closes, so their CPU is counted among the children's
    workers_cpu = (after.children_user + after.children_system) - (before.children_user + before.children_system)
    return {
        "strategies": list(config.strategies),
        "wall_s": t["wall_s"],
        "sim_seconds_total": t["sim_seconds_total"],
        "sim_seconds_per_run": {n: s["sim_seconds_per_run"]["mean"] for n, s in result["strategies"].items()},
        "parent_cpu_s": time.process_time() - cpu0,
        "workers_cpu_s": workers_cpu,
        "eci_mean": {n: s["eci_mean"]["mean"] for n, s in result["strategies"].items()},
        "efficiency": result["efficiency"],
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=150)
    p.add_argument("--horizon", type=int, default=1000)
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--planners-only", action="store_true", help="skip the four-strategy timing")
    p.add_argument("--out", default=str(RESULTS / "experiment.json"))
    args = p.parse_args(argv)

    load_before = os.getloadavg()
    cases = [("planners", ("decentralized", "centralized"))]
    if not args.planners_only:
        cases.append(("all", STRATEGIES))
    report: dict = {}
    for label, strategies in cases:
        config = ExperimentConfig(runs=args.runs, horizon=args.horizon, strategies=strategies)
        report[label] = timed(label, config, args.workers)
    for label, r in report.items():
        per_run = ", ".join(f"{n} {s:.3f}" for n, s in r["sim_seconds_per_run"].items())
        print(f"{label}: {args.runs} runs x {args.horizon} steps, {args.workers} workers: "
              f"wall {r['wall_s']:.1f} s, CPU {r['parent_cpu_s'] + r['workers_cpu_s']:.1f} s  "
              f"(simulation s/run: {per_run})")
    planners = report["planners"]["wall_s"]
    verdict = "PASS" if planners <= TARGET_S else "FAIL"
    print(f"both planners: {planners:.1f} s (target <= {TARGET_S:.0f} s: {verdict}); "
          f"load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "bench": "experiment",
        "config": {"scenario": "paper-5.3", "runs": args.runs, "horizon": args.horizon, "workers": args.workers},
        "timings": report,
        "target": {"planners_wall_s": TARGET_S, "pass": planners <= TARGET_S},
        "machine": machine(load_before),
    }, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
