"""The ``sitl experiment`` command line: options, validation, the table(s), the JSON and the plots.

One or more scenarios, each a name (``paper-5.3``, ``priority``,
``clustered``) or a mission file, either with ``+preset``s (``priority+lost``);
``--events`` and ``--events-file`` add scheduled events to every one of them.
Usage errors exit 2 before anything runs or is written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from sitl.batch.errors import ScenarioError
from sitl.batch.event_syntax import load_events, parse_events, split_scenario
from sitl.batch.events import PRESETS, Event
from sitl.batch.experiment import (
    RANKS,
    SCENARIOS,
    STRATEGIES,
    ExperimentConfig,
    is_scenario,
    label,
    run_experiment,
    scenario_problem,
    schedule,
)
from sitl.batch.progress import Progress
from sitl.batch.summary import format_scenarios, format_sweep, format_table
from sitl.batch.timeline import build_timeline

MAX_SCENARIOS = 50


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl experiment", description="Reproduce a paper experiment in the batch simulator.")
    p.add_argument("scenario", nargs="+",
                   help=f"scenario name ({', '.join(SCENARIOS)}) or a mission template file (.yaml), "
                        f"optionally with +presets ({', '.join(PRESETS)}), e.g. priority+lost")
    p.add_argument("--events", action="append", default=[], metavar="KIND@WHEN[:ARGS]",
                   help="a scheduled event for every scenario (repeatable), e.g. lost@0.3, add@0.4:25%%, nfz@0.3, "
                        "swap@0.5; see docs/MODEL.md")
    p.add_argument("--events-file", default=None, metavar="FILE",
                   help="scheduled events from a YAML/JSON list, after those of --events")
    p.add_argument("--runs", type=int, default=150, help="number of seeded runs (default 150)")
    p.add_argument("--horizon", type=int, default=1000, help="steps per run (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of run 0; run i uses seed + i")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes")
    p.add_argument("--strategies", default=",".join(STRATEGIES), help="comma-separated strategies to run")
    p.add_argument("--out", default="out/experiment", help="directory for results.json and the plots")
    p.add_argument("--json", dest="json_path", default=None, help="also write the JSON results here")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots (always skipped for several scenarios)")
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


def _config(parser: argparse.ArgumentParser, args: argparse.Namespace, scenario: str,
            events: tuple[Event, ...]) -> ExperimentConfig:
    for option, value in (("--runs", args.runs), ("--horizon", args.horizon), ("--workers", args.workers),
                          ("--max-expansions", args.max_expansions)):
        if value < 1:
            parser.error(f"{option} must be >= 1, got {value}")
    strategies = tuple(s.strip() for s in args.strategies.split(",") if s.strip())
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown or not strategies:
        parser.error(f"--strategies: unknown {', '.join(unknown) or '(none given)'}; known: {', '.join(STRATEGIES)}")
    return ExperimentConfig(scenario=scenario, runs=args.runs, horizon=args.horizon, seed=args.seed,
                            strategies=tuple(dict.fromkeys(strategies)), epoch=args.epoch,
                            max_expansions=args.max_expansions, rank=args.rank, events=events)


def _check_scenario(name: str) -> str | None:
    """Why ``name`` is not a scenario, or None."""
    try:
        base, _ = split_scenario(name)
    except ScenarioError as e:
        return str(e)
    if not is_scenario(name):
        return (f"unknown scenario {name!r}; known scenarios: {', '.join(SCENARIOS)} "
                "or a mission template file (.yaml)")
    if base not in SCENARIOS:
        from agentd.errors import MissionError
        from agentd.model.template import load_mission

        try:
            load_mission(base)
        except MissionError as e:
            return str(e)
    return None


def _check_schedule(config: ExperimentConfig) -> None:
    """Apply the schedule to run 0's mission so a bad event fails before anything runs."""
    _, problem = scenario_problem(config.scenario, config.seed, config.rank)
    build_timeline(problem, schedule(config), seed=config.seed, horizon=config.horizon)


def _write_json(data: dict, paths: list[Path]) -> None:
    text = json.dumps(data, indent=1, allow_nan=False)
    for path in paths:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(path)


def main(argv: list[str] | None = None) -> int:
    """``sitl experiment SCENARIO... [options]``: 0 on success, 2 on a usage error."""
    parser = _parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's usage errors (2) and --help (0)
        return int(exc.code or 0)
    if len(args.scenario) > MAX_SCENARIOS:
        print(f"sitl experiment: at most {MAX_SCENARIOS} scenarios, got {len(args.scenario)}", file=sys.stderr)
        return 2
    for name in args.scenario:
        problem = _check_scenario(name)
        if problem:
            print(f"sitl experiment: {problem}", file=sys.stderr)
            return 2
    try:
        events = parse_events(args.events)
        if args.events_file:
            events += load_events(args.events_file)
        configs = [_config(parser, args, name, events) for name in dict.fromkeys(args.scenario)]
        sweep = _positive_ints(parser, args.horizon_sweep, "--horizon-sweep") if args.horizon_sweep else None
        if sweep and len(configs) > 1:
            parser.error("--horizon-sweep takes one scenario")
        for config in configs:
            _check_schedule(config)
    except ScenarioError as e:
        print(f"sitl experiment: {e}", file=sys.stderr)
        return 2
    except SystemExit as exc:
        return int(exc.code or 0)
    out = Path(args.out)
    paths = [out / "results.json"] + ([Path(args.json_path)] if args.json_path else [])
    try:
        if sweep:
            return _sweep(configs, sweep, args.workers, paths)
        return _table(configs, args, out, paths)
    except ScenarioError as e:  # an event that cannot apply to some later run's mission
        print(f"sitl experiment: {e}", file=sys.stderr)
        return 1


def _sweep(configs: list[ExperimentConfig], sweep: list[int], workers: int, paths: list[Path]) -> int:
    entries = []
    for horizon in sweep:
        cfg = replace(configs[0], horizon=horizon)
        progress = Progress(cfg.runs, label=f"H={horizon}")
        result, _ = run_experiment(cfg, workers=workers, progress=progress)
        progress.close()
        entries.append(result)
    print(format_sweep(entries))
    _write_json({"sweep": entries, "paper": entries[0]["paper"]}, paths)
    print(f"\nwrote {', '.join(map(str, paths))}")
    return 0


def _table(configs: list[ExperimentConfig], args: argparse.Namespace, out: Path, paths: list[Path]) -> int:
    if len(configs) == 1:
        config = configs[0]
        progress = Progress(config.runs, label="runs")
        result, trace = run_experiment(config, workers=args.workers, trace_first=not args.no_plots,
                                       progress=progress)
        progress.close()
        print(format_table(result))
        _write_json(result, paths)
        written = list(map(str, paths))
        if not args.no_plots and trace is not None:
            from sitl.batch.plots import save_all  # matplotlib only when plots are wanted

            written += [str(p) for p in save_all(result, trace, out)]
        print(f"\nwrote {', '.join(written)}")
        return 0
    results = []
    for config in configs:
        progress = Progress(config.runs, label=label(config))
        result, _ = run_experiment(config, workers=args.workers, progress=progress)
        progress.close()
        results.append(result)
    print(format_scenarios(results))
    _write_json({"scenarios": results, "paper": results[0]["paper"]}, paths)
    print(f"\nwrote {', '.join(map(str, paths))}")
    return 0
