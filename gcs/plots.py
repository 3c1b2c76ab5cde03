"""The report's figures (matplotlib, Agg backend: no display needed).

- ``map.png``: the ROI, no-fly zones (hatched, with their safety margin dashed),
  threats (shaded), targets labelled with how often each was observed, and each
  vehicle's observation sequence as a coloured polyline along the obstacle-free
  legs it flew between the targets it observed (slightly offset per vehicle so
  shared legs stay visible);
- ``idleness.png``: every target's idleness over the window and the fleet's
  instantaneous ECI with its mean.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402
from matplotlib import transforms  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from shapely.geometry import Polygon as ShapelyPolygon  # noqa: E402

from agentd.errors import MissionError  # noqa: E402
from agentd.model.geometry import Geometry  # noqa: E402
from agentd.model.metrics import last_observed, observation_times  # noqa: E402
from gcs.report import Report  # noqa: E402

NFZ_COLOUR, THREAT_COLOUR = "#c0392b", "#e67e22"
LABELLED_TARGETS = 12  # above this many targets the idleness legend would drown the plot


def _colours(n: int) -> list[Any]:
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def _metrics_line(report: Report) -> str:
    m, step = report.metrics, report.window.step_s
    t_exp = "never" if math.isinf(m.t_exp) else f"{m.t_exp * step:g} s"
    return (f"t_exp {t_exp} · idle_worst {m.idle_worst * step:g} s · mean ECI {m.eci_mean:.4g} · "
            f"worst ECI {m.eci_worst:.4g} · utility mean {m.utility_mean:.3f}, worst {m.utility_worst:.3f}")


def _zones(ax: Any, report: Report) -> list[Any]:
    mission = report.mission
    ax.add_patch(PolygonPatch(mission.roi, closed=True, facecolor="#f3f5f7", edgecolor="#555555", linewidth=1.2,
                              zorder=0))
    for hole in mission.roi_holes:
        ax.add_patch(PolygonPatch(hole, closed=True, facecolor="white", edgecolor="#555555", hatch="..", zorder=1))
    for z in mission.no_fly_zones:
        ax.add_patch(PolygonPatch(z.polygon, closed=True, facecolor=NFZ_COLOUR, alpha=0.18, edgecolor="none", zorder=1))
        ax.add_patch(PolygonPatch(z.polygon, closed=True, fill=False, edgecolor=NFZ_COLOUR, hatch="////",
                                  linewidth=1.2, zorder=1))
        shape = ShapelyPolygon(z.polygon)
        if mission.nfz_margin_m > 0:
            xs, ys = shape.buffer(mission.nfz_margin_m).exterior.xy
            ax.plot(xs, ys, "--", color=NFZ_COLOUR, linewidth=0.8, alpha=0.8, zorder=1)
        c = shape.representative_point()
        label = f"{z.id}\n(added in flight)" if z.id in report.added_zones else z.id
        ax.annotate(label, (c.x, c.y), ha="center", va="center", fontsize=8, color=NFZ_COLOUR, weight="bold",
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.7}, zorder=2)
    for t in mission.threats:
        ax.add_patch(PolygonPatch(t.polygon, closed=True, facecolor=THREAT_COLOUR, alpha=0.28,
                                  edgecolor=THREAT_COLOUR, linewidth=1.0, zorder=1))
        x0, y0, _, _ = ShapelyPolygon(t.polygon).bounds  # a corner: the middle is where targets sit
        added = ", added in flight" if t.id in report.added_zones else ""
        ax.annotate(f"{t.id} (threat, {t.penalty:g}/m{added})", (x0, y0), textcoords="offset points", xytext=(3, 3),
                    ha="left", va="bottom", fontsize=7, color="#a04000", zorder=6)
    handles = [Patch(facecolor=NFZ_COLOUR, alpha=0.35, hatch="////", edgecolor=NFZ_COLOUR, label="no-fly zone")]
    if mission.nfz_margin_m > 0:
        handles.append(Line2D([], [], linestyle="--", color=NFZ_COLOUR, label=f"{mission.nfz_margin_m:g} m margin"))
    if mission.threats:
        handles.append(Patch(facecolor=THREAT_COLOUR, alpha=0.35, label="threat"))
    return handles


def _routes(ax: Any, fig: Any, report: Report) -> list[Any]:
    mission = report.mission
    geometry = Geometry.from_mission(mission)
    position = {t.id: t.position for t in mission.targets}
    legs: dict[tuple[str, str], np.ndarray] = {}
    handles = []
    vehicles = sorted(report.sequences)
    for i, (vid, colour) in enumerate(zip(vehicles, _colours(len(vehicles)))):
        seq = [target for _, target in report.sequences[vid]]
        angle = 2 * math.pi * i / max(1, len(vehicles))
        shift = transforms.offset_copy(ax.transData, fig=fig, x=2.5 * math.cos(angle), y=2.5 * math.sin(angle),
                                       units="points")
        points: list[np.ndarray] = [np.asarray([position[seq[0]]])]
        for a, b in zip(seq, seq[1:]):
            if (a, b) not in legs:
                try:
                    legs[(a, b)] = np.asarray(geometry.path(position[a], position[b]))
                except MissionError:  # a zone added in flight covers a target: draw the leg straight
                    legs[(a, b)] = np.asarray([position[a], position[b]])
            points.append(legs[(a, b)][1:])
        path = np.concatenate(points)
        ax.plot(path[:, 0], path[:, 1], "-", color=colour, linewidth=1.5, alpha=0.55, transform=shift, zorder=3)
        last = position[seq[-1]]
        ax.plot(*last, "o", color=colour, markersize=11, markeredgecolor="black", alpha=0.9, transform=shift, zorder=4)
        handles.append(Line2D([], [], color=colour, linewidth=2.5, label=f"UAV {vid}: {len(seq)} observation{'' if len(seq) == 1 else 's'}"))
    if vehicles:
        handles.append(Line2D([], [], marker="o", linestyle="none", color="grey", markeredgecolor="black",
                              markersize=9, label="last observation"))
    return handles


def _targets(ax: Any, report: Report) -> list[Any]:
    mission = report.mission
    counts = Counter(k for _, k in report.log)
    for k, t in enumerate(mission.targets):
        n = counts.get(k, 0)
        ax.plot(*t.position, "s", color="black", markersize=7, markeredgecolor="white", zorder=5)
        ax.annotate(f"{t.id} ×{n}", t.position, textcoords="offset points", xytext=(7, 6), fontsize=9,
                    color="black" if n else NFZ_COLOUR, weight="bold",
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "#999999", "alpha": 0.85}, zorder=6)
    homes = np.asarray([v.home for v in mission.vehicles])
    ax.plot(homes[:, 0], homes[:, 1], "*", color="gold", markersize=13, markeredgecolor="black", zorder=5)
    return [Line2D([], [], marker="s", linestyle="none", color="black", label="target ×times observed"),
            Line2D([], [], marker="*", linestyle="none", color="gold", markeredgecolor="black", markersize=12,
                   label="home")]


def mission_map(report: Report, path: Path) -> Path:
    """The map figure (see the module docstring)."""
    fig, ax = plt.subplots(figsize=(11, 8.5))
    handles = _zones(ax, report) + _routes(ax, fig, report) + _targets(ax, report)
    roi = np.asarray(report.mission.roi)
    pad = 0.04 * float(max(np.ptp(roi[:, 0]), np.ptp(roi[:, 1])))
    ax.set_xlim(roi[:, 0].min() - pad, roi[:, 0].max() + pad)
    ax.set_ylim(roi[:, 1].min() - pad, roi[:, 1].max() + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.grid(alpha=0.25)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    w = report.window
    fig.suptitle(f"mission {report.mission.name}: mission time {w.start_s:g}–{w.end_s:g} s, "
                 f"{report.metrics.observations} observations", fontsize=12)
    ax.set_title(_metrics_line(report), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _time_axis(report: Report) -> tuple[np.ndarray, str]:
    """Mission seconds of window steps 0..H, or seconds since the start when mission time is huge (UTC)."""
    w = report.window
    rel = np.arange(w.steps + 1) * w.step_s
    if abs(w.start_s) < 1e5:
        return w.start_s + rel, "mission time [s]"
    return rel, f"seconds since mission time {w.start_s:.0f} s"


def idleness(report: Report, path: Path) -> Path:
    """Per-target idleness (seconds since last observed) and the fleet's instantaneous ECI."""
    w, mission = report.window, report.mission
    x, xlabel = _time_axis(report)
    steps = np.arange(w.steps + 1)
    times = observation_times(report.log, len(mission.targets), w.steps)
    idle = np.array([(steps - last_observed(ts, w.steps)) * w.step_s for ts in times])
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7), sharex=True, gridspec_kw={"height_ratios": [3, 2]})
    labelled = len(mission.targets) <= LABELLED_TARGETS
    for t, row, colour in zip(mission.targets, idle, _colours(len(mission.targets))):
        top.plot(x, row, linewidth=1.0, alpha=0.75, color=colour, label=t.id if labelled else None)
    top.plot(x, idle.max(axis=0), color="black", linewidth=1.6, label="worst target")
    top.set_ylabel("idleness [s]")
    top.set_ylim(bottom=0)
    top.grid(alpha=0.3)
    top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    top.set_title(f"idleness: time since each target was last observed (mean {idle[:, 1:].mean():.1f} s, "
                  f"worst {report.metrics.idle_worst * w.step_s:g} s)", fontsize=10)
    bottom.plot(x, report.eci, color="crimson", linewidth=1.3, label="fleet ECI")
    bottom.axhline(report.metrics.eci_mean, color="crimson", linestyle="--", linewidth=0.9,
                   label=f"mean {report.metrics.eci_mean:.4g}")
    bottom.set_ylabel("instantaneous ECI")
    bottom.set_xlabel(xlabel)
    bottom.set_ylim(bottom=0)
    bottom.grid(alpha=0.3)
    bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.suptitle(f"mission {mission.name}: {report.metrics.observations} observations "
                 f"over {w.steps} steps of {w.step_s:g} s", fontsize=12)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
