"""16 vehicles x 200 targets: the set-up (legs, paths, exposure) and one 1000-step batch run.

Mission: deploy/missions/fleet16-200.yaml (3 km field, four no-fly zones, one
threat). Measured in one process, in this order:

1. **set-up, baseline in the same run**: the ``Problem`` tables built one leg
   at a time (``Geometry.distance``/``path``/``exposure`` per pair, the code
   before the batch) and in batch (``Problem``), on the first ``--slice``
   targets, to give the ratio on this machine now; with ``--full-baseline``
   also one at a time on all 200 (about half a minute);
2. **set-up at full size**: ``Geometry.from_mission`` + ``Problem`` on 200 targets;
3. **one batch run** of ``--horizon`` steps (decentralized by default), with a
   progress line every few seconds from inside the run, then the run's
   section 5.3 metrics and a digest of its log and trajectories (a speed-up
   must leave both unchanged).

Wall and CPU seconds are both reported: CPU is what the code costs when the
shared machine takes the core away. Targets (issue 11): set-up <= 5 s, the
1000-step decentralized run <= 30 s. Writes bench/results/scale.json.

    .venv/bin/python bench/bench_scale.py [--horizon 1000] [--strategies decentralized] [--full-baseline]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from agentd.model.eci import event_models
from agentd.model.geometry import Geometry
from agentd.model.metrics import run_metrics
from agentd.model.mission import Mission
from agentd.model.problem import Problem
from agentd.model.template import load_mission
from sitl import batch
from sitl.batch.baselines import TspCycleStrategy
from sitl.batch.progress import Progress, StepProgress
from machine import machine  # bench/machine.py (bench/ is a folder of scripts)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
MISSION = ROOT / "deploy" / "missions" / "fleet16-200.yaml"
TARGET_SETUP_S, TARGET_RUN_S = 5.0, 30.0


def timed(fn):
    """``(result, wall s, cpu s)`` of ``fn()``."""
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def one_at_a_time(mission: Mission) -> None:
    """The Problem's leg tables the way they were built before the batch: one geometry query per leg."""
    g = Geometry.from_mission(mission)
    pos = [t.position for t in mission.targets]
    for a in range(len(pos)):
        for b in range(a + 1, len(pos)):
            g.distance(pos[a], pos[b])
            if mission.threats:
                g.exposure(g.path(pos[a], pos[b]))
    for v in mission.vehicles:
        for p in pos:
            g.distance(p, v.home)


def batched(mission: Mission) -> Problem:
    """Geometry and Problem as the daemon and the simulator build them now."""
    return Problem(mission, Geometry.from_mission(mission))


def outcome(problem: Problem, result: batch.SimResult) -> dict:
    """The run's section 5.3 metrics and a digest of its log and trajectories.

    A speed-up must leave both unchanged: comparing them before and after is
    how a change to the planning core or the simulator shows it kept the
    behaviour (the digest covers every observation and every position).
    """
    metrics = run_metrics(event_models(problem.mission), problem.mission.beta, result.observations(),
                          result.horizon).as_dict()
    digest = hashlib.sha256(repr(result.log).encode())
    digest.update(result.trajectories.tobytes())
    return {"metrics": metrics, "digest": digest.hexdigest()[:16]}


def strategy(name: str, problem: Problem, seed: int):
    """The batch strategy called ``name``."""
    if name == "decentralized":
        return batch.DsaStrategy(problem, seed)
    if name == "centralized":
        return batch.CentralStrategy(problem)
    if name == "tsp":
        return TspCycleStrategy(problem)
    raise ValueError(name)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--horizon", type=int, default=1000, help="steps of the batch run")
    p.add_argument("--strategies", default="decentralized", help="comma-separated: decentralized,centralized,tsp")
    p.add_argument("--slice", type=int, default=60, help="targets of the same-run baseline comparison")
    p.add_argument("--full-baseline", action="store_true", help="also build all 200 targets one leg at a time")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(RESULTS / "scale.json"))
    args = p.parse_args(argv)
    names = [s for s in args.strategies.split(",") if s]
    bad = [s for s in names if s not in ("decentralized", "centralized", "tsp")]
    if bad or not 1 <= args.horizon <= 100_000 or not 2 <= args.slice <= 200:
        p.error(f"unknown strategy {bad}" if bad else "--horizon must be in 1..100000 and --slice in 2..200")
    load_before = os.getloadavg()
    mission = load_mission(MISSION)
    report: dict = {"bench": "scale", "mission": str(MISSION.relative_to(ROOT)), "targets": len(mission.targets),
                    "vehicles": len(mission.vehicles), "no_fly_zones": len(mission.no_fly_zones),
                    "threats": len(mission.threats)}

    part = replace(mission, targets=mission.targets[:args.slice])
    _, old_w, old_c = timed(lambda: one_at_a_time(part))
    _, new_w, new_c = timed(lambda: batched(part))
    report["setup_slice"] = {"targets": args.slice, "one_at_a_time": {"wall_s": old_w, "cpu_s": old_c},
                             "batch": {"wall_s": new_w, "cpu_s": new_c}, "cpu_ratio": old_c / new_c}
    print(f"set-up, {args.slice} targets, same run: one leg at a time {old_c:.2f} s CPU ({old_w:.2f} s wall), "
          f"batch {new_c:.3f} s CPU ({new_w:.3f} s wall): {old_c / new_c:.0f}x less CPU", flush=True)
    if args.full_baseline:
        print("set-up, 200 targets one leg at a time (the former code)...", flush=True)
        _, w, c = timed(lambda: one_at_a_time(mission))
        report["setup_full_one_at_a_time"] = {"wall_s": w, "cpu_s": c}
        print(f"  {c:.1f} s CPU ({w:.1f} s wall)", flush=True)
    problem, w, c = timed(lambda: batched(mission))
    report["setup"] = {"wall_s": w, "cpu_s": c, "target_s": TARGET_SETUP_S, "pass": w <= TARGET_SETUP_S}
    print(f"set-up, {len(mission.targets)} targets x {len(mission.vehicles)} vehicles, batch: {c:.2f} s CPU, "
          f"{w:.2f} s wall (target <= {TARGET_SETUP_S} s: {'PASS' if w <= TARGET_SETUP_S else 'FAIL'})", flush=True)

    report["runs"] = {}
    for name in names:
        bar = Progress(args.horizon, label=f"{name} steps", every_s=3.0)
        strat = StepProgress(strategy(name, problem, args.seed), bar)
        result, w, c = timed(lambda: batch.simulate(problem, strat, args.horizon))
        bar.update(args.horizon)
        bar.close()
        stats = result.stats
        row = {"horizon": args.horizon, "wall_s": w, "cpu_s": c, "observations": len(result.log),
               "epochs": stats.epochs, "planner_calls": stats.planner_calls, **outcome(problem, result)}
        if name == "decentralized":
            row.update(target_s=TARGET_RUN_S, **{"pass": w <= TARGET_RUN_S})
        report["runs"][name] = row
        print(f"{name}: {args.horizon} steps in {w:.1f} s wall, {c:.1f} s CPU; {stats.epochs} epochs, "
              f"{stats.planner_calls} planner calls, {len(result.log)} observations", flush=True)
        m = row["metrics"]
        print(f"  metrics: mean ECI {m['eci_mean']!r}, ECI_worst {m['eci_worst']!r}, idle_worst {m['idle_worst']}, "
              f"t_exp {m['t_exp']}, worst utility {m['utility_worst']!r}; log+trajectory digest {row['digest']}",
              flush=True)

    print(f"\n{'figure':44s} {'issue 11 (before)':>18s} {'now':>10s} {'target':>8s}")
    print(f"{'set-up, 16 x 200 with zones (s)':44s} {'~45':>18s} {report['setup']['wall_s']:10.2f} {'<= 5':>8s}")
    for name, row in report["runs"].items():
        before = {"decentralized": "116 (with set-up)", "tsp": "46 (with set-up)"}.get(name, "-")
        print(f"{name + ', 1000-step run (s)':44s} {before:>18s} {row['wall_s']:10.1f} "
              f"{'<= 30' if name == 'decentralized' else '-':>8s}")
    report["machine"] = machine(load_before)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    print(f"load average {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
