"""Piecewise-in-time p_e against constant p_e: one planning call and one batch run.

The paper's 20-target section 5.3 mission is flown six ways in the same run,
each with the constant cost and with a linear one: every target with the
constant ``p_e`` 1e-4 (the baseline), with four pieces that all hold 1e-4
("flat": the same numbers, so the same search, held as a non-stationary
model: the ratio is the cost of the piecewise sums alone), and with a rate
that changes (1e-4, 3e-4 from step 60, 5e-5 from step 150, 2e-4 from step
400; these plans differ from the baseline's, so their ratio also holds the
planner's different search). For each: the wall time of one DSA batch run of 200 steps
(decentralized, seeded), and the latency of one micro planning call on the
requests that run issued. With ``--stepwise`` the piecewise rows are also run
with the former step-by-step gain (a local copy of the pre-closed-form code),
to show what the closed forms saved.

Target: flat within 2x of constant (run time and mean call). Writes bench/results/piecewise.json.

    .venv/bin/python bench/bench_piecewise.py [--seeds 5] [--horizon 200] [--stepwise]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from agentd.model.eci import UtilityModel
from agentd.model.mission import CostModel, Mission, PiecewiseRate
from agentd.model.problem import FreeSpace, Problem
from agentd.planning import micro
from agentd.planning.micro import PlanRequest
from sitl.batch import simulator
from sitl.batch.scenarios import paper_mission
from machine import machine  # bench/machine.py (bench/ is a folder of scripts)

RESULTS = Path(__file__).resolve().parent / "results"
TARGET_RATIO = 2.0
PIECEWISE = PiecewiseRate(starts=(0.0, 60.0, 150.0, 400.0), values=(1e-4, 3e-4, 5e-5, 2e-4))
FLAT = PiecewiseRate(starts=(0.0, 60.0, 150.0, 400.0), values=(1e-4, 1e-4, 1e-4, 1e-4))  # pieces, constant's numbers
RATES = {"constant": None, "flat": FLAT, "piecewise": PIECEWISE}


def variant(mission: Mission, kind: str) -> Mission:
    """``mission`` with every target's p_e and cost set for one row of the table (``rate[-linear]``)."""
    rate = RATES[kind.removesuffix("-linear")]
    cost = CostModel(kind="linear", c=0.05) if kind.endswith("-linear") else CostModel()
    return replace(mission, targets=tuple(replace(t, p_e=rate or t.p_e, cost=cost) for t in mission.targets))


def baseline_of(kind: str) -> str:
    """The constant-p_e row with the same cost model."""
    return "constant-linear" if "-linear" in kind else "constant"


def stepwise_gain(self: UtilityModel, k: int, last: int, obs: int, window_end: int) -> float:
    """The gain as it was computed before the closed forms: a double loop over steps."""
    if obs > window_end:
        return 0.0
    table = self._tables[k]
    if table is not None:
        return table.prefix(window_end - obs) - (table.prefix(window_end - last) - table.prefix(obs - last - 1))
    m = self.models[k]

    def eci(a: int, t: int) -> float:
        return sum(m.p_at(s) * m.cost(t - s) for s in range(a, t))
    return sum(self.beta ** eci(obs, t) - self.beta ** eci(last, t) for t in range(obs, window_end + 1))


def _timed_run(kind: str, seed: int, horizon: int) -> float:
    """CPU seconds (this thread) of one seeded DSA batch run, set-up excluded."""
    problem = Problem(variant(paper_mission(seed), kind), FreeSpace())
    c0 = time.thread_time()
    simulator.simulate(problem, simulator.DsaStrategy(problem, seed), horizon)
    return time.thread_time() - c0


def _timed_calls(kind: str, seed: int, horizon: int) -> list[float]:
    """CPU ms of each planning call of one run, timed as the run issues it (caches as warm as in flight)."""
    ms: list[float] = []

    def timing(problem: Problem, request: PlanRequest):
        c0 = time.thread_time_ns()
        out = micro.best_plan(problem, request)
        ms.append((time.thread_time_ns() - c0) / 1e6)
        return out

    saved = simulator.best_plan
    simulator.best_plan = timing  # a wrapper, same results
    try:
        _timed_run(kind, seed, horizon)
    finally:
        simulator.best_plan = saved
    return ms


def measure(kinds: list[str], seeds: range, horizon: int, stepwise: set[str]) -> dict[str, dict]:
    """Every kind on every seed, interleaved (kind inside seed) so machine noise hits all rows alike."""
    runs: dict[str, list[float]] = {k: [] for k in kinds}
    calls: dict[str, list[float]] = {k: [] for k in kinds}
    saved_gain = UtilityModel.gain
    for seed in seeds:
        for kind in kinds:
            if kind in stepwise:
                UtilityModel.gain = stepwise_gain  # type: ignore[method-assign]
            try:
                runs[kind].append(_timed_run(kind.split(" ")[0], seed, horizon))
                calls[kind].extend(_timed_calls(kind.split(" ")[0], seed, horizon))
            finally:
                UtilityModel.gain = saved_gain  # type: ignore[method-assign]
        print(f"  seed {seed}: done", flush=True)
    rows = {}
    for kind in kinds:
        a = np.asarray(calls[kind])
        rows[kind] = {"run_cpu_s_median": float(np.median(runs[kind])), "runs": len(runs[kind]), "calls": int(a.size),
                      "call_p50_ms": float(np.percentile(a, 50)), "call_p99_ms": float(np.percentile(a, 99)),
                      "call_mean_ms": float(a.mean())}
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5, help="seeded batch runs per row")
    p.add_argument("--horizon", type=int, default=200, help="steps per batch run")
    p.add_argument("--stepwise", action="store_true", help="also time the former step-by-step gain")
    p.add_argument("--out", default=str(RESULTS / "piecewise.json"))
    args = p.parse_args(argv)
    if args.seeds < 1 or not 1 <= args.horizon <= 100_000:
        p.error("--seeds must be >= 1 and --horizon in 1..100000")
    load_before = os.getloadavg()
    kinds = ["constant", "flat", "piecewise", "constant-linear", "flat-linear", "piecewise-linear"]
    stepwise = {f"{k} (stepwise, before)" for k in ("piecewise", "piecewise-linear")} if args.stepwise else set()
    rows = measure(kinds + sorted(stepwise), range(args.seeds), args.horizon, stepwise)
    print(f"\n20 targets, 4 vehicles, DSA, {args.seeds} runs x {args.horizon} steps per row (CPU time of this "
          f"thread, so other processes on the machine do not count); every planning call of those runs timed")
    print(f"{'p_e':36s} {'run s':>7s} {'x const':>8s} {'calls':>6s} {'p50 ms':>7s} {'mean ms':>8s} {'x const':>8s} "
          f"{'p99 ms':>7s} {'x const':>8s}")
    for kind, r in rows.items():
        base = rows[baseline_of(kind)]
        r["baseline"] = baseline_of(kind)
        r["run_ratio"] = r["run_cpu_s_median"] / base["run_cpu_s_median"]
        r["call_mean_ratio"] = r["call_mean_ms"] / base["call_mean_ms"]
        r["call_p99_ratio"] = r["call_p99_ms"] / base["call_p99_ms"]
        print(f"{kind:36s} {r['run_cpu_s_median']:7.3f} {r['run_ratio']:8.2f} {r['calls']:6d} {r['call_p50_ms']:7.3f} "
              f"{r['call_mean_ms']:8.3f} {r['call_mean_ratio']:8.2f} {r['call_p99_ms']:7.3f} {r['call_p99_ratio']:8.2f}")
    # "flat" rows fly exactly the constant rows' search (same numbers, held as pieces): their ratio is the
    # cost of the piecewise sums alone; the "piecewise" rows also plan differently (other rates, other itineraries)
    worst = max(max(rows[k]["run_ratio"], rows[k]["call_mean_ratio"]) for k in ("flat", "flat-linear"))
    other = max(max(rows[k]["run_ratio"], rows[k]["call_mean_ratio"]) for k in ("piecewise", "piecewise-linear"))
    verdict = "PASS" if worst <= TARGET_RATIO else "FAIL"
    print(f"\n(x const: against the constant row of the same cost model; 'flat' = four pieces of the constant's rate,\n"
          f" so the same search and the ratio is the piecewise sums' own cost; 'piecewise' rates also change the plans)")
    print(f"worst flat / constant ratio {worst:.2f} (target <= {TARGET_RATIO}: {verdict}); piecewise / constant "
          f"{other:.2f}; load average {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "bench": "piecewise", "what": "planning call and 200-step batch run, piecewise vs constant p_e",
        "seeds": args.seeds, "horizon": args.horizon, "piecewise": {"starts_s": PIECEWISE.starts,
                                                                     "values": PIECEWISE.values},
        "rows": rows, "target": {"ratio": TARGET_RATIO, "worst_ratio": worst, "pass": worst <= TARGET_RATIO,
                                  "piecewise_worst_ratio": other},
        "machine": machine(load_before),
    }, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
