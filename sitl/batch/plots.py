"""The experiment's figures (matplotlib, Agg backend: no display needed).

- ``metrics_vs_paper.png``: t_exp, idle_worst, mean ECI and ECI_worst of every
  strategy (mean with its 95% interval) beside the paper's Table 5-1 rows;
- ``trajectories.png``: run 0's paths, one panel per strategy;
- ``idleness.png``: run 0's per-target idleness over time and the fleet's
  instantaneous ECI, one panel per strategy.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402

from agentd.model.metrics import last_observed, observation_times  # noqa: E402
from sitl.batch.summary import PAPER  # noqa: E402

_STEPS = (("t_exp", "t_exp"), ("idle_worst", "idle_worst"))
_ECI = (("eci_mean", "mean ECI"), ("eci_worst", "ECI_worst"))
_TRAJ_STEPS = 200  # the first steps of the run: a whole run's paths would be a scribble
_IDLE_STEPS = 400  # enough for the transient and several revisit cycles


def _colours(n: int) -> list:
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def metrics_vs_paper(result: Mapping[str, Any], path: Path) -> Path:
    """Grouped bars: each strategy (with 95% CI error bars) and the paper's two rows."""
    names = list(result["strategies"])
    series = [(n, result["strategies"][n], False) for n in names] + [(f"paper {n}", p, True) for n, p in PAPER.items()]
    palette = dict(zip(names, _colours(len(names))))
    # a paper row wears its planner's colour, lighter and hatched
    colours = [palette[n] for n in names] + [palette.get(n, "#999999") for n in PAPER]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, metrics, scale, ylabel in ((axes[0], _STEPS, 1.0, "steps"), (axes[1], _ECI, 1000.0, "ECI × 1000")):
        width = 0.8 / len(series)
        x = np.arange(len(metrics))
        for j, (label, data, is_paper) in enumerate(series):
            if is_paper:
                heights = [float(data[m]) * scale for m, _ in metrics]
                errors = None
            else:
                heights = [(data[m]["mean"] or 0.0) * scale for m, _ in metrics]
                errors = [(data[m]["ci95"] or 0.0) * scale for m, _ in metrics]
            ax.bar(x + (j - (len(series) - 1) / 2) * width, heights, width, yerr=errors, capsize=3,
                   color=colours[j], alpha=0.45 if is_paper else 1.0, hatch="//" if is_paper else None,
                   edgecolor="black", linewidth=0.5, label=label)
        ax.set_xticks(x, [label for _, label in metrics])
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    axes[1].legend(fontsize=8, loc="upper right")
    cfg = result["config"]
    fig.suptitle(f"{cfg['scenario']}: {cfg['runs']} runs × {cfg['horizon']} steps vs the paper's Table 5-1"
                 " (error bars: 95% CI)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _panels(n: int, *, stacked: bool) -> tuple[Any, list]:
    if stacked:
        fig, axes = plt.subplots(n, 1, figsize=(11, 2.6 * n), sharex=True, squeeze=False)
        return fig, list(axes[:, 0])
    cols = 2 if n > 1 else 1
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 5.2 * rows), squeeze=False)
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def trajectories(trace: Mapping[str, Any], path: Path, steps: int = _TRAJ_STEPS) -> Path:
    """Targets with their ids and each vehicle's path over the run's first ``steps`` steps."""
    scene, runs = trace["scene"], trace["strategies"]
    steps = min(steps, scene["horizon"])
    pos = np.asarray(scene["positions"])
    fig, axes = _panels(len(runs), stacked=False)
    for ax, (name, run) in zip(axes, runs.items()):
        traj = np.asarray(run["trajectories"])[: steps + 1]
        for i, (vid, colour) in enumerate(zip(run["vehicles"], _colours(len(run["vehicles"])))):
            ax.plot(traj[:, i, 0], traj[:, i, 1], "-", color=colour, linewidth=1.1, alpha=0.8, label=f"UAV {vid}")
            ax.plot(traj[-1, i, 0], traj[-1, i, 1], "o", color=colour, markersize=6, markeredgecolor="black")
        ax.plot(pos[:, 0], pos[:, 1], "s", color="black", markersize=5, zorder=3)
        for tid, (x, y) in zip(scene["ids"], pos):
            ax.annotate(tid, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
        homes = np.asarray(list(scene["homes"].values()))
        ax.plot(homes[:, 0], homes[:, 1], "*", color="gold", markersize=14, markeredgecolor="black", zorder=4)
        ax.set_title(f"{name}: steps 0–{steps}", fontsize=10)
        ax.set_aspect("equal")
        ax.grid(alpha=0.2)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(f"run 0 (seed {scene['seed']}): targets ■, start ★, position at step {steps} ●")
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def idleness(trace: Mapping[str, Any], path: Path, steps: int = _IDLE_STEPS) -> Path:
    """Every target's idleness (steps since its last observation) and the fleet's instantaneous ECI."""
    scene, runs = trace["scene"], trace["strategies"]
    horizon, n = scene["horizon"], len(scene["ids"])
    shown = min(steps, horizon)
    t = np.arange(horizon + 1)
    idles = {}
    for name, run in runs.items():
        times = observation_times([(tt, k) for tt, _, k in run["log"]], n, horizon)
        idles[name] = np.array([t - last_observed(ts, horizon) for ts in times])
    idle_top = max(float(v[:, : shown + 1].max()) for v in idles.values()) * 1.05 or 1.0
    eci_top = max(float(np.max(run["eci"][: shown + 1])) for run in runs.values()) * 1.05 or 1.0
    fig, axes = _panels(len(runs), stacked=True)
    for ax, (name, run) in zip(axes, runs.items()):
        idle = idles[name]
        for k in range(n):
            ax.plot(t[: shown + 1], idle[k, : shown + 1], linewidth=0.5, alpha=0.45)
        ax.plot(t[: shown + 1], idle[:, : shown + 1].max(axis=0), color="black", linewidth=0.8, label="worst target")
        ax.set_ylabel("idleness [steps]")
        ax.set_ylim(0, idle_top)
        ax.set_title(f"{name}: mean idleness over the whole run ({horizon} steps) {idle[:, 1:].mean():.1f}",
                     fontsize=10)
        twin = ax.twinx()
        twin.plot(t[: shown + 1], run["eci"][: shown + 1], color="crimson", linewidth=1.2, label="fleet ECI")
        twin.set_ylabel("fleet ECI", color="crimson")
        twin.set_ylim(0, eci_top)
        ax.legend(loc="upper left", fontsize=7)
        twin.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("step")
    fig.suptitle(f"run 0 (seed {scene['seed']}), steps 0–{shown}: per-target idleness (thin), "
                 "worst target (black), fleet instantaneous ECI (red)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def save_all(result: Mapping[str, Any], trace: Mapping[str, Any], out: Path) -> list[Path]:
    """Write the three figures into ``out``; return their paths."""
    out.mkdir(parents=True, exist_ok=True)
    return [metrics_vs_paper(result, out / "metrics_vs_paper.png"), trajectories(trace, out / "trajectories.png"),
            idleness(trace, out / "idleness.png")]
