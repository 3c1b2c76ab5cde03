"""Latency of one micro-level planning call on the paper's 20-target missions.

The requests are the very ones the planners issue in flight: a few seeded
section 5.3 runs (DSA and the centralized planner) are simulated with the
planner call wrapped to record each ``PlanRequest``, so the idleness pictures,
committed prefixes and conflict-free candidate sets are realistic. A
deterministic sample of them is then timed, one call at a time:

- ``best_plan`` at the budget the fleet uses (``max_expansions`` 48, the default);
- the anytime generator ``plan`` drained to exhaustion at several budgets, with
  the score it reaches relative to the largest budget (what the cut costs).

The garbage collector stays on, but the recorded fixtures are frozen out of
it (``gc.freeze``): otherwise every full collection rescans thousands of
recorded requests a daemon never holds, and the max column measures that.

Target (issue 11): p99 of one call on 20 candidates under 1 ms. Writes bench/results/planner.json.

    .venv/bin/python bench/bench_planner.py [--calls 2000] [--seeds 4]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import random
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from agentd.model.problem import FreeSpace, Problem
from agentd.planning import central, micro
from agentd.planning.micro import PlanRequest, best_plan, plan
from sitl.batch import simulator
from sitl.batch.scenarios import paper_mission
from machine import machine  # bench/machine.py (bench/ is a folder of scripts)

RESULTS = Path(__file__).resolve().parent / "results"
TARGET_P99_MS = 1.0  # issue 11: one planning call on 20 candidates, p99 <= 1 ms (the first target was 5 ms)
DEFAULT_BUDGET = PlanRequest.__dataclass_fields__["max_expansions"].default


def record_requests(seeds: range, horizon: int) -> list[tuple[Problem, PlanRequest]]:
    """Every planning request DSA and the centralized planner make on the seeded missions."""
    recorded: list[tuple[Problem, PlanRequest]] = []

    def recording(problem: Problem, request: PlanRequest):
        recorded.append((problem, request))
        return micro.best_plan(problem, request)

    saved = simulator.best_plan, central.best_plan
    simulator.best_plan = central.best_plan = recording  # the bench's only hook: a wrapper, same results
    try:
        for seed in seeds:
            problem = Problem(paper_mission(seed), FreeSpace())
            simulator.simulate(problem, simulator.DsaStrategy(problem, seed), horizon)
            simulator.simulate(problem, simulator.CentralStrategy(problem), horizon)
    finally:
        simulator.best_plan, central.best_plan = saved
    return recorded


def percentiles(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"calls": int(a.size), "mean_ms": float(a.mean()), "p50_ms": float(np.percentile(a, 50)),
            "p90_ms": float(np.percentile(a, 90)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def time_calls(sample: list[tuple[Problem, PlanRequest]], call) -> tuple[list[float], list[float], list[float]]:
    """Wall ms, CPU ms (this thread) and resulting score of ``call(problem, request)`` per request, after a warm-up.

    Wall time is what a deadline sees; CPU time is what the code costs when
    other processes on a shared machine take the core away mid-call.
    """
    for problem, request in sample[:50]:
        call(problem, request)
    ms, cpu, scores = [], [], []
    wall_clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    for problem, request in sample:
        c0, t0 = cpu_clock(), wall_clock()
        it = call(problem, request)
        t1, c1 = wall_clock(), cpu_clock()
        ms.append((t1 - t0) / 1e6)
        cpu.append((c1 - c0) / 1e6)
        scores.append(it.score)
    return ms, cpu, scores


def drain(problem: Problem, request: PlanRequest):
    """Exhaust the anytime generator; keep the last (best) itinerary."""
    last = None
    for last in plan(problem, request):
        pass
    return last


def bench_workload(name: str, sample: list[tuple[Problem, PlanRequest]], budgets: list[int]) -> dict:
    """best_plan at the fleet's budget, then the drained generator at every budget; printed and returned."""
    ms, cpu, _ = time_calls(sample, best_plan)
    fleet = percentiles(ms)
    fleet["cpu"] = percentiles(cpu)
    print(f"\n[{name}] best_plan at max_expansions={DEFAULT_BUDGET} (what the fleet runs):")
    print(f"  wall p50 {fleet['p50_ms']:.3f} ms  p90 {fleet['p90_ms']:.3f} ms  p99 {fleet['p99_ms']:.3f} ms  "
          f"max {fleet['max_ms']:.3f} ms  over {fleet['calls']} calls  "
          f"-> p99 < {TARGET_P99_MS} ms: {'PASS' if fleet['p99_ms'] < TARGET_P99_MS else 'FAIL'}")
    c = fleet["cpu"]
    print(f"  cpu  p50 {c['p50_ms']:.3f} ms  p90 {c['p90_ms']:.3f} ms  p99 {c['p99_ms']:.3f} ms  max {c['max_ms']:.3f} ms")
    per_budget: dict[int, dict] = {}
    scores_at: dict[int, list[float]] = {}
    for budget in budgets:
        # big budgets cost more per call: time fewer of them (a prefix of the same sample), at least 200
        n = max(200, min(len(sample), int(len(sample) * 64 / max(budget, 64))))
        ms, _, scores_at[budget] = time_calls([(pb, replace(r, max_expansions=budget)) for pb, r in sample[:n]], drain)
        per_budget[budget] = percentiles(ms)
    top = budgets[-1]
    common = min(len(v) for v in scores_at.values())
    print(f"[{name}] anytime generator drained, per budget (mean score vs budget {top} on {common} shared requests):")
    for budget in budgets:
        st = per_budget[budget]
        ratios = [a / b for a, b in zip(scores_at[budget][:common], scores_at[top][:common]) if b > 0]
        st["score_vs_largest_budget"] = float(np.mean(ratios)) if ratios else None
        print(f"  max_expansions={budget:5d}: p50 {st['p50_ms']:7.3f} ms  p90 {st['p90_ms']:7.3f} ms  "
              f"p99 {st['p99_ms']:7.3f} ms  max {st['max_ms']:7.3f} ms  ({st['calls']} calls)  "
              f"score {st['score_vs_largest_budget']:.4f}")
    return {"best_plan": {"max_expansions": DEFAULT_BUDGET, **fleet},
            "drained_generator": {str(b): st for b, st in per_budget.items()}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=2000, help="timed calls at the fleet's budget")
    p.add_argument("--seeds", type=int, default=4, help="seeded missions to sample requests from")
    p.add_argument("--horizon", type=int, default=600, help="steps of each sampling run")
    p.add_argument("--budgets", default="16,48,128,512,2048", help="max_expansions budgets for the drained generator")
    p.add_argument("--out", default=str(RESULTS / "planner.json"))
    args = p.parse_args(argv)

    load_before = os.getloadavg()
    t0 = time.perf_counter()
    recorded = record_requests(range(args.seeds), args.horizon)
    rng = random.Random(0)
    sample = rng.sample(recorded, min(args.calls, len(recorded)))
    sizes = [len(r.candidates) for _, r in sample]
    committed = sum(r.situation.committed is not None for _, r in sample)
    print(f"recorded {len(recorded)} planning requests from {args.seeds} missions x 2 planners x {args.horizon} steps "
          f"in {time.perf_counter() - t0:.1f} s; timing {len(sample)} of them")
    print(f"  candidates per request: mean {np.mean(sizes):.1f}, max {max(sizes)}; "
          f"{committed / len(sample):.0%} with a committed first visit; 20 targets each")

    # The recorded fixtures are a far bigger heap than a daemon holds; keep the collector on (the
    # planner's own garbage still counts) but stop it rescanning the fixtures on every full pass.
    gc.collect()
    gc.freeze()
    budgets = [int(b) for b in args.budgets.split(",")]
    workloads = {
        "in-flight": sample,
        # the same pictures with nothing excluded: the widest search a 20-target call can face
        "all-20-candidates": [(pb, replace(r, candidates=frozenset(range(pb.n)))) for pb, r in sample],
    }
    report = {name: bench_workload(name, reqs, budgets) for name, reqs in workloads.items()}
    worst_p99 = max(r["best_plan"]["p99_ms"] for r in report.values())

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "bench": "planner",
        "what": "one micro-level planning call, 20-target paper-5.3 missions, requests recorded in flight",
        "requests": {"recorded": len(recorded), "timed": len(sample), "mean_candidates": float(np.mean(sizes)),
                     "committed_fraction": committed / len(sample), "seeds": args.seeds, "horizon": args.horizon},
        "workloads": report,
        "target": {"p99_ms": TARGET_P99_MS, "worst_p99_ms": worst_p99, "pass": worst_p99 < TARGET_P99_MS},
        "machine": machine(load_before),
    }, indent=1) + "\n")
    print(f"\nworst p99 of one best_plan call: {worst_p99:.3f} ms (target < {TARGET_P99_MS} ms: "
          f"{'PASS' if worst_p99 < TARGET_P99_MS else 'FAIL'}); load average {load_before[0]:.2f} before, "
          f"{os.getloadavg()[0]:.2f} after (2 cores, shared)")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
