"""The one table ``make bench`` ends with: each issue-11 figure, the number the issue measured, ours, the ratio.

Each row reads one field of one bench's JSON in bench/results/; a bench that
did not run (or whose JSON lacks the field) shows ``-`` rather than a stale or
made-up number. The "issue" column is what issue 11 measured before the work.
The source column names the JSON and the profile that wrote it (bench/run_all.py
stamps it: ``quick``, ``full``; ``by hand`` when a bench ran outside the runner);
a figure from a bench the quick profile ran smaller than the full one is marked
``*``, and what the quick form left out is listed under the table.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

RESULTS = Path(__file__).resolve().parent / "results"

# (figure, issue's number, its unit's target, JSON file, how to read ours from it)
Row = tuple[str, float | None, str, str, Callable[[dict[str, Any]], float]]
ROWS: list[Row] = [
    ("epoch across 4 agentd, exchange p99 (ms)", 29.6, "<= 5", "negotiation.json",
     lambda d: d["headline"]["exchange_p99_ms_4"]),
    ("  the same, p50 (ms)", 16.1, "-", "negotiation.json", lambda d: d["headline"]["exchange_p50_ms_4"]),
    ("  with the epoch timers' skew wait, p99 (ms)", 29.6, "-", "negotiation.json",
     lambda d: d["headline"]["epoch_p99_ms_4"]),
    ("  raw Zenoh round trip, same run, p99 (ms)", 0.3, "-", "negotiation.json", lambda d: d["headline"]["raw_p99_ms_4"]),
    ("  exchange p99 / (exchanges x raw p99)", None, "<= 3", "negotiation.json", lambda d: d["headline"]["ratio_4"]),
    ("epoch across 16 agentd, exchange p99 (ms)", None, "<= 15", "negotiation.json",
     lambda d: d["headline"]["exchange_p99_ms_16"]),
    ("  rounds timed out, 16 agentd", None, "0", "negotiation.json", lambda d: d["headline"]["timed_out_16"]),
    ("  one agentd's CPU per epoch, 16 agentd (ms)", None, "report", "negotiation.json",
     lambda d: d["headline"]["cpu_ms_per_epoch_16"]),
    ("emulated DSA epoch, 4 processes, p99 (ms)", 29.6, "<= 5", "transport.json",
     lambda d: d["dsa_epoch"]["epoch"]["p99_ms"]),
    ("150-run paper-5.3, both planners, 2 workers (s)", 67.0, "<= 20", "experiment.json",
     lambda d: d["timings"]["planners"]["wall_s"]),
    ("planning call, 20 candidates, p99 (ms)", 3.0, "<= 1", "planner.json",
     lambda d: d["workloads"]["all-20-candidates"]["best_plan"]["p99_ms"]),
    ("planning call, 200 targets, p99 (ms CPU)", None, "report", "planning_curve.json",
     lambda d: d["rows"]["200"]["cpu_p99_ms"]),
    ("verified Planning budget / that p99", None, "> 1", "planning_curve.json",
     lambda d: d["rows"]["200"]["budget_over_cpu_p99"]),
    ("agentd RSS, example mission (MB)", 107.0, "<= 60", "memory.json", lambda d: d["rows"]["agentd, example"]["rss_mb"]),
    ("agentd USS, example mission (MB)", None, "-", "memory.json", lambda d: d["rows"]["agentd, example"]["uss_mb"]),
    ("agentd RSS, 200 targets (MB)", None, "report", "memory.json",
     lambda d: d["rows"]["agentd, fleet16-200"]["rss_mb"]),
    ("set-up, 16 x 200 with zones (s wall)", 45.0, "<= 5", "scale.json", lambda d: d["setup"]["wall_s"]),
    ("set-up, 16 x 200 with zones (s CPU)", None, "-", "scale.json", lambda d: d["setup"]["cpu_s"]),
    ("  the same, one leg at a time, same run (s CPU)", None, "-", "scale.json",
     lambda d: d["setup_full_one_at_a_time"]["cpu_s"]),
    ("1000-step run 16 x 200, decentralized (s)", 116.0, "<= 30", "scale.json",
     lambda d: d["runs"]["decentralized"]["wall_s"]),
    ("  the same run (s CPU)", None, "-", "scale.json", lambda d: d["runs"]["decentralized"]["cpu_s"]),
    ("piecewise / constant p_e, worst ratio", None, "<= 2", "piecewise.json", lambda d: d["target"]["worst_ratio"]),
]


def _read(results: Path, name: str) -> dict[str, Any] | None:
    try:
        data = json.loads((results / name).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def table(fresh: set[str] | None = None, results: Path = RESULTS) -> list[str]:
    """The summary lines; ``fresh`` names the JSON files written by this run (others are marked stale)."""
    lines = [f"{'figure (issue 11)':48s} {'issue':>8s} {'now':>9s} {'now/issue':>10s} {'target':>7s}  source"]
    smaller: dict[str, str] = {}
    for figure, before, target, name, read in ROWS:
        data = _read(results, name)
        try:
            now = float(read(data)) if data is not None else None
        except (KeyError, TypeError, ValueError):
            now = None
        ratio = f"{now / before:10.2f}" if now is not None and before else f"{'-':>10s}"
        shown = f"{now:9.2f}" if now is not None else f"{'-':>9s}"
        issue = f"{before:8.1f}" if before is not None else f"{'-':>8s}"
        if data is None:
            note = "-"
        else:
            profile = data.get("profile") or "by hand"
            if data.get("profile_smaller"):
                smaller[name] = data["profile_smaller"]
                profile += "*"
            note = f"{name} {profile}"
            if fresh is not None and name not in fresh:
                note += " (not from this run)"
        lines.append(f"{figure:48s} {issue} {shown} {ratio} {target:>7s}  {note}")
    if smaller:
        lines.append("* the quick profile ran this bench smaller than the full one (make bench-full) does:")
        lines.extend(f"  {name}: {what}" for name, what in smaller.items())
    return lines
