"""``sitl experiment``: the paper's section 5.3 experiment, our numbers beside Table 5-1.

Theory of operation. Run ``i`` builds the scenario's mission from seed
``seed + i`` and flies *every* strategy on that same mission (DSA's RNG also
gets ``seed + i``), so strategies are compared run by run. Runs are spread
over a spawn-safe process pool; each worker returns the per-run section 5.3
metrics of every strategy and, when both planners ran, the summary of that
run's instantaneous efficiency E_neg(t) (eq. 13). Results are put back in run
order, so the same seed gives the same numbers whatever the worker count.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

from agentd.model.metrics import efficiency, instantaneous_eci, run_metrics
from agentd.model.mission import Mission, PlannerConfig, Rank
from agentd.model.problem import FreeSpace, Problem
from sitl.baselines import GreedyStrategy, TspCycleStrategy
from sitl.batch import CentralStrategy, DsaStrategy, Strategy, simulate
from sitl.progress import Progress
from sitl.scenarios import clustered_mission, paper_mission, priority_mission
from sitl.summary import PAPER, PAPER_EFFICIENCY, format_sweep, format_table, summarize_strategy

SCENARIOS: dict[str, Callable[[int], Mission]] = {"paper-5.3": paper_mission, "priority": priority_mission,
                                                  "clustered": clustered_mission}
STRATEGIES: tuple[str, ...] = ("decentralized", "centralized", "tsp-cycle", "greedy")
RANKS: tuple[str, ...] = tuple(r.value for r in Rank)


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """Everything that determines an experiment's numbers (timing aside)."""

    scenario: str = "paper-5.3"
    runs: int = 150
    horizon: int = 1000
    seed: int = 0
    strategies: tuple[str, ...] = STRATEGIES
    epoch: str = "event"
    max_expansions: int = 48
    rank: str | None = None  # the planner's ranking (planner.rank); None: the scenario's own

    def __post_init__(self) -> None:
        if not is_scenario(self.scenario):
            raise ValueError(f"unknown scenario {self.scenario!r}; known: {', '.join(SCENARIOS)}")
        if self.runs < 1 or self.horizon < 1 or self.max_expansions < 1:
            raise ValueError("runs, horizon and max_expansions must be >= 1")
        unknown = [s for s in self.strategies if s not in STRATEGIES]
        if unknown or not self.strategies:
            raise ValueError(f"unknown strategies {unknown}; known: {', '.join(STRATEGIES)}")
        if self.epoch not in ("event", "periodic"):
            raise ValueError(f"epoch must be 'event' or 'periodic', got {self.epoch!r}")
        if self.rank is not None and self.rank not in RANKS:
            raise ValueError(f"rank must be one of {', '.join(RANKS)}, got {self.rank!r}")


@dataclass(frozen=True, kw_only=True)
class RunOutcome:
    """What one worker sends back for one run."""

    index: int
    seed: int
    metrics: dict[str, dict[str, Any]]
    sim_seconds: dict[str, float]
    stats: dict[str, dict[str, int]]
    efficiency: dict[str, float] | None = None  # sum, steps, mean, min of E_neg(t) over this run
    trace: dict[str, Any] | None = field(default=None, repr=False)  # run 0's trajectories and logs, for plots


def make_strategy(name: str, problem: Problem, seed: int, config: ExperimentConfig) -> Strategy:
    """A fresh strategy instance for one run."""
    if name == "decentralized":
        return DsaStrategy(problem, seed, max_expansions=config.max_expansions)
    if name == "centralized":
        return CentralStrategy(problem, max_expansions=config.max_expansions)
    if name == "tsp-cycle":
        return TspCycleStrategy(problem)
    if name == "greedy":
        return GreedyStrategy(problem)
    raise ValueError(f"unknown strategy {name!r}")


def is_scenario(name: str) -> bool:
    """A named scenario, or a mission template file (same targets every run, seeds vary the negotiation)."""
    return name in SCENARIOS or name.endswith((".yaml", ".yml"))


def scenario_problem(name: str, seed: int, rank: str | None = None) -> tuple[Mission, Problem]:
    """The mission of run ``seed`` and its planning problem (with the mission's own geometry for files).

    ``rank`` replaces the mission's ``planner.rank`` when given.
    """
    from agentd.model.geometry import Geometry
    from agentd.model.template import load_mission

    named = name in SCENARIOS
    mission = SCENARIOS[name](seed) if named else load_mission(name)
    if rank is not None:
        mission = replace(mission, planner=PlannerConfig(rank=Rank(rank)))
    return mission, Problem(mission, FreeSpace() if named else Geometry.from_mission(mission))


def run_one(config: ExperimentConfig, index: int, keep_trace: bool = False) -> RunOutcome:
    """Fly every strategy of ``config`` on run ``index``'s mission."""
    seed = config.seed + index
    mission, problem = scenario_problem(config.scenario, seed, config.rank)
    models, horizon = problem.utility.models, config.horizon
    metrics: dict[str, dict[str, Any]] = {}
    seconds: dict[str, float] = {}
    stats: dict[str, dict[str, int]] = {}
    eci: dict[str, Any] = {}
    traces: dict[str, dict[str, Any]] = {}
    for name in config.strategies:
        t0 = time.perf_counter()
        strategy = make_strategy(name, problem, seed, config)
        result = simulate(problem, strategy, horizon, epoch=config.epoch)
        seconds[name] = time.perf_counter() - t0
        log = result.observations()
        metrics[name] = run_metrics(models, mission.beta, log, horizon).as_dict()
        stats[name] = asdict(result.stats)
        if keep_trace or name in ("decentralized", "centralized"):
            eci[name] = instantaneous_eci(models, log, horizon)
        if keep_trace:
            traces[name] = {"trajectories": result.trajectories, "log": result.log, "vehicles": result.vehicles,
                            "eci": eci[name]}
    eff = None
    if "decentralized" in eci and "centralized" in eci:
        e = efficiency(eci["centralized"], eci["decentralized"])
        if e.size:
            eff = {"sum": float(e.sum()), "steps": int(e.size), "mean": float(e.mean()), "min": float(e.min())}
    trace = None
    if keep_trace:
        scene = {"ids": problem.ids, "positions": problem.positions, "homes": problem.homes, "seed": seed,
                 "horizon": horizon}
        trace = {"scene": scene, "strategies": traces}
    return RunOutcome(index=index, seed=seed, metrics=metrics, sim_seconds=seconds, stats=stats, efficiency=eff,
                      trace=trace)


def _run_task(task: tuple[ExperimentConfig, int, bool]) -> RunOutcome:
    return run_one(*task)


def run_runs(config: ExperimentConfig, *, workers: int, trace_first: bool = False,
             progress: Progress | None = None) -> list[RunOutcome]:
    """Every run of ``config``, in run order; a pool of ``workers`` processes when > 1."""
    tasks = [(config, i, trace_first and i == 0) for i in range(config.runs)]
    outcomes: list[RunOutcome] = []
    if workers <= 1 or config.runs == 1:
        for task in tasks:
            outcomes.append(_run_task(task))
            if progress:
                progress.advance()
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes=min(workers, config.runs)) as pool:
            for outcome in pool.imap_unordered(_run_task, tasks, chunksize=1):
                outcomes.append(outcome)
                if progress:
                    progress.advance()
    return sorted(outcomes, key=lambda o: o.index)


def summarize(config: ExperimentConfig, outcomes: list[RunOutcome], *, wall_s: float, workers: int) -> dict:
    """The JSON-ready result: config, paper, per-strategy summaries, efficiency, per-run data, timing."""
    strategies = {name: summarize_strategy([o.metrics[name] for o in outcomes], [o.sim_seconds[name] for o in outcomes])
                  for name in config.strategies}
    effs = [o.efficiency for o in outcomes if o.efficiency is not None]
    eff = None
    if effs:
        steps = sum(e["steps"] for e in effs)
        eff = {"mean": math.fsum(e["sum"] for e in effs) / steps, "min": min(e["min"] for e in effs),
               "steps": steps, "runs": len(effs), "definition": "pooled over every step of every run"}
    runs = [{"run": o.index, "seed": o.seed, "metrics": o.metrics, "efficiency": o.efficiency, "stats": o.stats,
             "sim_seconds": o.sim_seconds} for o in outcomes]
    return {
        "config": {**asdict(config), "strategies": list(config.strategies)},
        "paper": {"table_5_1": PAPER, "efficiency": PAPER_EFFICIENCY},
        "ci": "Student-t 95% half-width, t(0.975, n-1) * s / sqrt(n)",
        "strategies": strategies,
        "efficiency": eff,
        "runs": runs,
        "timing": {"wall_s": wall_s, "workers": workers,
                   "sim_seconds_total": {n: math.fsum(o.sim_seconds[n] for o in outcomes) for n in config.strategies}},
    }


def run_experiment(config: ExperimentConfig, *, workers: int = 1, trace_first: bool = False,
                   progress: Progress | None = None) -> tuple[dict, dict[str, Any] | None]:
    """Run and summarize; also return run 0's trace when ``trace_first``."""
    t0 = time.perf_counter()
    outcomes = run_runs(config, workers=workers, trace_first=trace_first, progress=progress)
    result = summarize(config, outcomes, wall_s=time.perf_counter() - t0, workers=workers)
    return result, outcomes[0].trace


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl experiment", description="Reproduce a paper experiment in the batch simulator.")
    p.add_argument("scenario", help=f"scenario name ({', '.join(SCENARIOS)}) or a mission template file (.yaml)")
    p.add_argument("--runs", type=int, default=150, help="number of seeded runs (default 150)")
    p.add_argument("--horizon", type=int, default=1000, help="steps per run (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0; run i uses seed + i")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--strategies", default=",".join(STRATEGIES), help="comma-separated strategies to run")
    p.add_argument("--out", default="out/experiment", help="directory for results.json and the plots")
    p.add_argument("--json", dest="json_path", default=None, help="also write the JSON results here")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--epoch", choices=("event", "periodic"), default="event", help="when decisions are taken")
    p.add_argument("--max-expansions", type=int, default=48, help="micro planner expansion budget")
    p.add_argument("--rank", choices=RANKS, default=None,
                   help="how the planner ranks itineraries, overriding the scenario's planner.rank "
                        "(total: window utility, the paper's; rate: utility per step)")
    p.add_argument("--horizon-sweep", default=None, metavar="H1,H2,...",
                   help="repeat the summary at several horizons (use fewer --runs, e.g. 30)")
    return p


def _positive_ints(parser: argparse.ArgumentParser, text: str, option: str) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        parser.error(f"{option}: expected comma-separated integers, got {text!r}")
    if not values or any(v < 1 for v in values):
        parser.error(f"{option}: expected positive integers, got {text!r}")
    return values


def _config(parser: argparse.ArgumentParser, args: argparse.Namespace) -> ExperimentConfig:
    for option, value in (("--runs", args.runs), ("--horizon", args.horizon), ("--workers", args.workers),
                          ("--max-expansions", args.max_expansions)):
        if value < 1:
            parser.error(f"{option} must be >= 1, got {value}")
    strategies = tuple(s.strip() for s in args.strategies.split(",") if s.strip())
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown or not strategies:
        parser.error(f"--strategies: unknown {', '.join(unknown) or '(none given)'}; known: {', '.join(STRATEGIES)}")
    return ExperimentConfig(scenario=args.scenario, runs=args.runs, horizon=args.horizon, seed=args.seed,
                            strategies=tuple(dict.fromkeys(strategies)), epoch=args.epoch,
                            max_expansions=args.max_expansions, rank=args.rank)


def _write_json(data: dict, paths: list[Path]) -> None:
    text = json.dumps(data, indent=1, allow_nan=False)
    for path in paths:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    """``sitl experiment SCENARIO [options]``: 0 on success, 2 on a usage error."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's usage errors (2) and --help (0)
        return int(exc.code or 0)
    if not is_scenario(args.scenario):
        print(f"sitl experiment: unknown scenario {args.scenario!r}; known scenarios: {', '.join(SCENARIOS)} "
              "or a mission template file (.yaml)", file=sys.stderr)
        return 2
    if args.scenario not in SCENARIOS:
        from agentd.errors import MissionError
        from agentd.model.template import load_mission

        try:
            load_mission(args.scenario)
        except MissionError as e:
            print(f"sitl experiment: {e}", file=sys.stderr)
            return 2
    try:
        config = _config(parser, args)
        sweep = _positive_ints(parser, args.horizon_sweep, "--horizon-sweep") if args.horizon_sweep else None
    except SystemExit as exc:
        return int(exc.code or 0)
    out = Path(args.out)
    paths = [out / "results.json"] + ([Path(args.json_path)] if args.json_path else [])
    if sweep:
        entries = []
        for horizon in sweep:
            cfg = replace(config, horizon=horizon)
            progress = Progress(cfg.runs, label=f"H={horizon}")
            result, _ = run_experiment(cfg, workers=args.workers, progress=progress)
            progress.close()
            entries.append(result)
        print(format_sweep(entries))
        _write_json({"sweep": entries, "paper": entries[0]["paper"]}, paths)
        print(f"\nwrote {', '.join(map(str, paths))}")
        return 0
    progress = Progress(config.runs, label="runs")
    result, trace = run_experiment(config, workers=args.workers, trace_first=not args.no_plots, progress=progress)
    progress.close()
    print(format_table(result))
    _write_json(result, paths)
    written = list(map(str, paths))
    if not args.no_plots and trace is not None:
        from sitl.plots import save_all  # matplotlib only when plots are wanted

        written += [str(p) for p in save_all(result, trace, out)]
    print(f"\nwrote {', '.join(written)}")
    return 0
