"""Summaries of the batch experiment: means with Student-t 95% intervals, and the printed tables.

Pure: numbers in, dictionaries and text out. The paper's Table 5-1 (and its
efficiency figures) live here so the table and the JSON show them side by side.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping, Sequence

METRICS: tuple[str, ...] = ("t_exp", "idle_worst", "eci_mean", "eci_worst", "utility_mean", "utility_worst")

# Table 5-1 and the efficiency analysis of section 5.3 (the paper gives no target utilities).
PAPER: dict[str, dict[str, float | None]] = {
    "centralized": {"t_exp": 94, "idle_worst": 138, "eci_mean": 0.0923, "eci_worst": 0.0138,
                    "utility_mean": None, "utility_worst": None},
    "decentralized": {"t_exp": 86, "idle_worst": 113, "eci_mean": 0.0944, "eci_worst": 0.0113,
                      "utility_mean": None, "utility_worst": None},
}
PAPER_EFFICIENCY: dict[str, float] = {"mean": 0.9896, "min": 0.6063}

_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)


def t975(df: int) -> float:
    """The 97.5% quantile of Student's t with ``df`` degrees of freedom (table, then Cornish-Fisher)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959963984540054
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def describe(values: Iterable[float | None]) -> dict[str, float | int | None]:
    """Mean, sample std, Student-t 95% half-width, min and max of the finite values."""
    xs = [float(v) for v in values if v is not None and math.isfinite(v)]
    n = len(xs)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci95": None, "min": None, "max": None}
    mean = math.fsum(xs) / n
    std = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1)) if n > 1 else None
    ci = t975(n - 1) * std / math.sqrt(n) if std is not None else None
    return {"n": n, "mean": mean, "std": std, "ci95": ci, "min": min(xs), "max": max(xs)}


def summarize_strategy(per_run: Sequence[Mapping[str, float | None]], sim_seconds: Sequence[float]) -> dict:
    """Per-metric descriptions over the runs of one strategy, plus simulation time per run."""
    out: dict = {m: describe(r[m] for r in per_run) for m in METRICS}
    out["uncovered_runs"] = sum(1 for r in per_run if r["t_exp"] is None)
    out["sim_seconds_per_run"] = describe(sim_seconds)
    return out


def _cell(d: Mapping[str, float | int | None] | float | None, fmt: str) -> str:
    if d is None:
        return "—"
    if isinstance(d, (int, float)):
        return format(d, fmt)
    if d["mean"] is None:
        return "—"
    ci = d["ci95"]
    return f"{format(d['mean'], fmt)} ± {format(ci, fmt)}" if ci is not None else format(d["mean"], fmt)


_COLUMNS = (("t_exp", "t_exp", ".1f"), ("idle_worst", "idle_worst", ".1f"), ("eci_mean", "mean ECI", ".4f"),
            ("eci_worst", "ECI_worst", ".4f"), ("utility_mean", "mean μ_T", ".5f"),
            ("utility_worst", "worst μ_T", ".5f"))


def _grid(header: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1) -> list[str]:
    """Aligned text columns: the first ``left`` ones flush left (names), the rest flush right (numbers)."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(r: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))

    return [line(header), "  ".join("-" * w for w in widths), *(line(r) for r in rows)]


def format_table(result: Mapping) -> str:
    """The paper's Table 5-1 with our strategies beside it, the efficiency and the timing."""
    cfg, summaries = result["config"], result["strategies"]
    header = ["planner", *(label for _, label, _ in _COLUMNS), "sim s/run"]
    rows = []
    for name, s in summaries.items():
        rows.append([name, *(_cell(s[m], fmt) for m, _, fmt in _COLUMNS), _cell(s["sim_seconds_per_run"]["mean"], ".3f")])
    paper = cfg["scenario"] == "paper-5.3" and not cfg.get("schedule")
    for name, p in (PAPER.items() if paper else ()):
        rows.append([f"paper {name}", *(_cell(p[m], ".0f" if m in ("t_exp", "idle_worst") else fmt)
                                        for m, _, fmt in _COLUMNS), "—"])
    lines = [f"scenario {cfg.get('label', cfg['scenario'])}: {cfg['runs']} runs x {cfg['horizon']} steps, seeds {cfg['seed']}.."
             f"{cfg['seed'] + cfg['runs'] - 1}, epoch={cfg['epoch']}, max_expansions={cfg['max_expansions']}"
             + (f", rank={cfg['rank']}" if cfg.get("rank") else ""),
             "mean ± Student-t 95% half-width over the runs", ""]
    lines += _grid(header, rows)
    for name, s in summaries.items():
        if s["uncovered_runs"]:
            lines.append(f"note: {name} never observed some target in {s['uncovered_runs']} runs (left out of t_exp)")
    eff = result.get("efficiency")
    if eff:
        lines += ["", f"E_neg(t) = ECI_central / ECI_decentralized (eq. 13), over {eff['steps']} steps of "
                      f"{eff['runs']} runs: mean {eff['mean']:.4f}"
                      + (f" (paper {PAPER_EFFICIENCY['mean']:.4f})" if paper else "")
                      + f", min {eff['min']:.4f}" + (f" (paper {PAPER_EFFICIENCY['min']:.4f})" if paper else "")]
    t = result["timing"]
    lines.append(f"wall time {t['wall_s']:.1f} s on {t['workers']} worker(s)")
    return "\n".join(lines)


def format_sweep(sweep: Sequence[Mapping]) -> str:
    """One compact table: every strategy at every horizon of a horizon sweep."""
    header = ["horizon", "planner", "runs", "t_exp", "idle_worst", "mean ECI", "ECI_worst", "E_neg mean", "E_neg min"]
    rows = []
    for entry in sweep:
        eff = entry.get("efficiency") or {}
        for name, s in entry["strategies"].items():
            with_eff = name == "decentralized" and eff
            rows.append([str(entry["config"]["horizon"]), name, str(entry["config"]["runs"]),
                         _cell(s["t_exp"], ".1f"), _cell(s["idle_worst"], ".1f"), _cell(s["eci_mean"], ".4f"),
                         _cell(s["eci_worst"], ".4f"), f"{eff['mean']:.4f}" if with_eff else "",
                         f"{eff['min']:.4f}" if with_eff else ""])
    return "\n".join(["horizon sweep (mean ± Student-t 95% half-width)", "", *_grid(header, rows, left=2)])


def eci_ratios(summaries: Mapping[str, Mapping], baseline: str = "tsp-cycle") -> dict[str, float | None]:
    """Each strategy's mean ECI over ``baseline``'s (None when the baseline did not run or is 0)."""
    base = summaries.get(baseline, {}).get("eci_mean", {}).get("mean")
    return {name: (s["eci_mean"]["mean"] / base if base and s["eci_mean"]["mean"] is not None else None)
            for name, s in summaries.items()}


def format_scenarios(results: Sequence[Mapping]) -> str:
    """One table for several scenarios: a row group per scenario, the same columns, the ratio to the cycle."""
    header = ["scenario", "planner", "runs", *(label for _, label, _ in _COLUMNS), "ECI / cycle", "sim s/run"]
    rows = []
    for result in results:
        cfg, summaries = result["config"], result["strategies"]
        ratios = eci_ratios(summaries)
        for i, (name, s) in enumerate(summaries.items()):
            rows.append([cfg.get("label", cfg["scenario"]) if i == 0 else "", name, str(cfg["runs"]),
                         *(_cell(s[m], fmt) for m, _, fmt in _COLUMNS),
                         f"{ratios[name]:.3f}" if ratios[name] is not None else "—",
                         _cell(s["sim_seconds_per_run"]["mean"], ".3f")])
    first = results[0]["config"]
    lines = [f"{len(results)} scenarios, {first['horizon']} steps per run, seeds from {first['seed']}, "
             f"epoch={first['epoch']}, max_expansions={first['max_expansions']}",
             "mean ± Student-t 95% half-width over the runs; ECI / cycle: mean ECI over the TSP cycle's", ""]
    lines += _grid(header, rows, left=2)
    wall = sum(r["timing"]["wall_s"] for r in results)
    lines.append(f"wall time {wall:.1f} s on {results[0]['timing']['workers']} worker(s)")
    return "\n".join(lines)
