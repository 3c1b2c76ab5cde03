"""``sitl experiment``: the paper's section 5.3 experiment, our numbers beside Table 5-1.

Theory of operation. Run ``i`` builds the scenario's mission from seed
``seed + i`` and flies *every* strategy on that same mission (DSA's RNG also
gets ``seed + i``), so strategies are compared run by run. Runs are spread
over a spawn-safe process pool; each worker returns the per-run section 5.3
metrics of every strategy and, when both planners ran, the summary of that
run's instantaneous efficiency E_neg(t) (eq. 13). Results are put back in run
order, so the same seed gives the same numbers whatever the worker count.

Dynamic scenarios: a scenario name may carry event presets
(``priority+lost``) and ``--events`` / ``--events-file`` add scheduled events
(``sitl.batch.events``); run ``i``'s events are resolved from seed ``seed + i``
(``sitl.batch.timeline``) and every strategy flies the same schedule. Several
scenarios in one command are reported in one table, and the JSON then holds
one entry per scenario.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Callable

from agentd.model.metrics import efficiency, instantaneous_eci, run_metrics
from agentd.model.mission import Mission, PlannerConfig, Rank
from agentd.model.problem import FreeSpace, Problem
from sitl.batch.baselines import GreedyStrategy, TspCycleStrategy
from sitl.batch.errors import ScenarioError
from sitl.batch.event_syntax import split_scenario
from sitl.batch.events import Event
from sitl.batch.progress import Progress
from sitl.batch.scenarios import clustered_mission, paper_mission, priority_mission
from sitl.batch.simulator import CentralStrategy, DsaStrategy, NegotiatorStrategy, Strategy, simulate
from sitl.batch.summary import PAPER, PAPER_EFFICIENCY, summarize_strategy
from sitl.batch.timeline import build_timeline

SCENARIOS: dict[str, Callable[[int], Mission]] = {"paper-5.3": paper_mission, "priority": priority_mission,
                                                  "clustered": clustered_mission}
STRATEGIES: tuple[str, ...] = ("patrol", "decentralized", "centralized", "tsp-cycle", "greedy")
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
    events: tuple[Event, ...] = ()  # scheduled events, after the scenario name's presets

    def __post_init__(self) -> None:
        if not all(isinstance(e, Event) for e in self.events):
            raise ValueError("events must be sitl.batch.events.Event instances")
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
    if name == "patrol":
        return NegotiatorStrategy(problem, seed, kind="patrol", max_expansions=config.max_expansions)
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
    """A named scenario or a mission template file (same targets every run), either with ``+preset``s."""
    try:
        base, _ = split_scenario(name)
    except ScenarioError:
        return False
    return base in SCENARIOS or base.endswith((".yaml", ".yml"))


def schedule(config: ExperimentConfig) -> tuple[Event, ...]:
    """Every scheduled event of ``config``: its scenario's presets, then its own events."""
    return split_scenario(config.scenario)[1] + config.events


def label(config: ExperimentConfig) -> str:
    """The scenario as the tables name it: the name with its presets, then any extra events."""
    return config.scenario + "".join(f" {e.spec()}" for e in config.events)


def scenario_problem(name: str, seed: int, rank: str | None = None) -> tuple[Mission, Problem]:
    """The mission of run ``seed`` and its planning problem (with the mission's own geometry for files).

    ``rank`` replaces the mission's ``planner.rank`` when given.
    """
    from agentd.model.geometry import Geometry
    from agentd.model.template import load_mission

    name = split_scenario(name)[0]
    named = name in SCENARIOS
    mission = SCENARIOS[name](seed) if named else load_mission(name)
    if rank is not None:
        mission = replace(mission, planner=PlannerConfig(rank=Rank(rank)))
    return mission, Problem(mission, FreeSpace() if named else Geometry.from_mission(mission))


def run_one(config: ExperimentConfig, index: int, keep_trace: bool = False) -> RunOutcome:
    """Fly every strategy of ``config`` on run ``index``'s mission."""
    seed = config.seed + index
    mission, problem = scenario_problem(config.scenario, seed, config.rank)
    horizon = config.horizon
    try:
        timeline = build_timeline(problem, schedule(config), seed=seed, horizon=horizon)
    except ScenarioError as e:
        raise ScenarioError(f"{label(config)}, seed {seed}: {e}") from None
    models, spans = timeline.models, timeline.spans
    metrics: dict[str, dict[str, Any]] = {}
    seconds: dict[str, float] = {}
    stats: dict[str, dict[str, int]] = {}
    eci: dict[str, Any] = {}
    traces: dict[str, dict[str, Any]] = {}
    for name in config.strategies:
        t0 = time.perf_counter()
        strategy = make_strategy(name, problem, seed, config)
        result = simulate(problem, strategy, horizon, epoch=config.epoch, timeline=timeline)
        seconds[name] = time.perf_counter() - t0
        log = result.observations()
        metrics[name] = run_metrics(models, mission.beta, log, horizon, spans).as_dict()
        stats[name] = asdict(result.stats)
        if keep_trace or name in ("decentralized", "centralized"):
            eci[name] = instantaneous_eci(models, log, horizon, spans)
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
        scene = {"ids": timeline.ids, "positions": timeline.positions, "homes": timeline.homes, "seed": seed,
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
        "config": {**asdict(config), "strategies": list(config.strategies),
                   "events": [e.spec() for e in config.events], "label": label(config),
                   "schedule": [e.spec() for e in schedule(config)]},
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


def main(argv: list[str] | None = None) -> int:
    """``sitl experiment SCENARIO... [options]`` (the command line lives in ``sitl.batch.experiment_cli``)."""
    from sitl.batch.experiment_cli import main as cli_main

    return cli_main(argv)
