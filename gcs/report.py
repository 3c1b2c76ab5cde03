"""``gcs report``: the section 5.3 metrics of a flown mission, from the vehicles' observation logs.

Theory of operation. The logs hold observations ``(vehicle, target, t)`` in
mission seconds. The report covers a *window* ``[start, end]`` on the mission's
step grid: mission time ``t`` is step ``round((t - start) / step_s)`` of the
window, and the metrics are those of ``agentd.model.metrics.run_metrics`` over
steps ``1..H`` — every target counts as freshly observed at the window start
and the open gap of each target at the window end counts as idleness (so
``idle_worst`` is never optimistic). The event models are the mission's,
shifted to the window (a piecewise P_E keeps its mission-time schedule). The
default window starts one observation time (at least one step) before the
earliest observation and ends at the latest.

The computation is pure (:func:`build_report`); :func:`write_report` writes
``report.json``, ``report.md`` and, through :mod:`gcs.plots`, ``map.png`` and
``idleness.png``.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from agentd.model.eci import EventModel, event_models
from agentd.model.metrics import RunMetrics, instantaneous_eci, observation_times, run_metrics
from agentd.model.mission import Mission, NoFlyZone, Threat
from agentd.wire import Observation
from gcs.errors import GcsFailure, UsageError
from gcs.logs import LogRead

EPS = 1e-9


@dataclass(frozen=True, kw_only=True)
class Window:
    """The reported span of mission time, ``start_s`` and ``end_s`` on the step grid."""

    start_s: float
    end_s: float
    step_s: float

    @property
    def steps(self) -> int:
        return int(round((self.end_s - self.start_s) / self.step_s))

    @property
    def offset(self) -> int:
        """The mission step at which the window starts."""
        return int(round(self.start_s / self.step_s))

    def step(self, t: float) -> int:
        """The window step of mission time ``t``."""
        return int(round((t - self.start_s) / self.step_s))


def choose_window(mission: Mission, observations: Sequence[Observation], start: float | None = None,
                  end: float | None = None) -> Window:
    """The window to report on: the given bounds, or around the observations, snapped to steps."""
    step = mission.step_s
    times = [o.t for o in observations]
    if start is None:
        if not times:
            raise GcsFailure("no observations to report on (and no --start)")
        start = min(times) - max(mission.t_obs, step)
    if end is None:
        if not times:
            raise GcsFailure("no observations to report on (and no --end)")
        end = max(times)
    for option, value in (("--start", start), ("--end", end)):
        if not math.isfinite(value):
            raise UsageError(option, f"expected a finite mission time in seconds, got {value}")
    start_s = math.floor(start / step + EPS) * step
    end_s = math.ceil(end / step - EPS) * step
    if end_s < start_s + step:
        raise UsageError("--end", f"expected an end at least one step ({step:g} s) after the start {start_s:g} s, "
                         f"got {end:g} s")
    return Window(start_s=start_s, end_s=end_s, step_s=step)


def shifted_model(m: EventModel, offset: int) -> EventModel:
    """``m`` seen from mission step ``offset``: step 0 of the result is step ``offset`` of ``m``."""
    if m.stationary or offset == 0:
        return m
    current = m.p_at(offset)
    later = [(s - offset, p) for s, p in zip(m.starts, m.p) if s > offset]
    return EventModel(starts=(0, *(s for s, _ in later)), p=(current, *(p for _, p in later)), linear=m.linear, c=m.c)


@dataclass(frozen=True, kw_only=True)
class Report:
    """Everything the report files show; ``log`` is ``(window step, target index)``."""

    mission: Mission
    window: Window
    metrics: RunMetrics
    log: tuple[tuple[int, int], ...]
    sequences: dict[int, tuple[tuple[float, str], ...]]  # per vehicle: (mission t, target id), in time order
    eci: np.ndarray  # the fleet's instantaneous ECI at window steps 0..H
    sources: tuple[dict[str, Any], ...]
    duplicates: int
    unknown_targets: dict[str, int]
    outside_window: int
    added_zones: frozenset[str] = frozenset()  # ids of zones added during the flight (gcs nfz/threat add)

    def target_rows(self) -> list[dict[str, Any]]:
        """Per target: observations in the window, first and last (mission s), worst gap (s)."""
        w, h = self.window, self.window.steps
        rows = []
        for target, ts in zip(self.mission.targets, observation_times(self.log, len(self.mission.targets), h)):
            bounds = [0, *ts, h]
            rows.append({
                "id": target.id,
                "observations": len(ts),
                "first_s": w.start_s + ts[0] * w.step_s if ts else None,
                "last_s": w.start_s + ts[-1] * w.step_s if ts else None,
                "worst_gap_s": max(b - a for a, b in zip(bounds, bounds[1:])) * w.step_s,
            })
        return rows

    def vehicle_rows(self) -> list[dict[str, Any]]:
        return [{"vehicle": v, "observations": len(seq), "targets": len({t for _, t in seq}),
                 "first_s": seq[0][0], "last_s": seq[-1][0]} for v, seq in sorted(self.sequences.items())]

    def as_json(self) -> dict[str, Any]:
        m, w = self.metrics.as_dict(), self.window
        seconds = {"t_exp_s": None if m["t_exp"] is None else m["t_exp"] * w.step_s,
                   "idle_worst_s": m["idle_worst"] * w.step_s}
        return {
            "mission": {"name": self.mission.name, "revision": self.mission.revision,
                        "targets": len(self.mission.targets), "vehicles": len(self.mission.vehicles)},
            "window": {"start_s": w.start_s, "end_s": w.end_s, "step_s": w.step_s, "steps": w.steps},
            "metrics": {**m, **seconds},
            "targets": self.target_rows(),
            "vehicles": self.vehicle_rows(),
            "sources": list(self.sources),
            "duplicates_removed": self.duplicates,
            "unknown_targets": dict(self.unknown_targets),
            "outside_window": self.outside_window,
            "zones_added_in_flight": sorted(self.added_zones),
        }


def build_report(mission: Mission, observations: Sequence[Observation], window: Window,
                 sources: Sequence[LogRead] = (), duplicates: int = 0, added_zones: frozenset[str] = frozenset()) -> Report:
    """The report of merged, deduplicated ``observations`` over ``window``."""
    index = {t.id: k for k, t in enumerate(mission.targets)}
    unknown: Counter[str] = Counter()
    log: list[tuple[int, int]] = []
    sequences: dict[int, list[tuple[float, str]]] = {}
    outside = 0
    for o in sorted(observations, key=lambda o: (o.t, o.vehicle)):
        if o.target not in index:
            unknown[o.target] += 1
            continue
        step = window.step(o.t)
        if not 0 < step <= window.steps:
            outside += 1
            continue
        log.append((step, index[o.target]))
        sequences.setdefault(o.vehicle, []).append((o.t, o.target))
    models = tuple(shifted_model(m, window.offset) for m in event_models(mission))
    return Report(
        mission=mission, window=window, metrics=run_metrics(models, mission.beta, log, window.steps),
        log=tuple(log), sequences={v: tuple(s) for v, s in sequences.items()},
        eci=instantaneous_eci(models, log, window.steps),
        sources=tuple({"state_dir": str(s.state_dir), "records": len(s.observations), "corrupt": s.corrupt,
                       "log_present": s.present} for s in sources),
        duplicates=duplicates, unknown_targets=dict(unknown), outside_window=outside, added_zones=added_zones)


def _fmt(v: float | None, digits: int = 4) -> str:
    return "never" if v is None else f"{v:.{digits}g}"


def markdown(report: Report) -> str:
    """report.md: the window, the metrics, per-target and per-vehicle tables, the figures."""
    j, w = report.as_json(), report.window
    m = j["metrics"]
    never = [r["id"] for r in j["targets"] if r["observations"] == 0]
    t_exp = (f"{m['t_exp']:g} steps ({m['t_exp_s']:g} s)" if m["t_exp"] is not None
             else f"never: {', '.join(never)} not observed")
    lines = [
        f"# Mission report: {report.mission.name}", "",
        f"Window: mission time {w.start_s:g} s to {w.end_s:g} s ({w.steps} steps of {w.step_s:g} s); "
        f"{report.metrics.observations} observations by {len(report.sequences)} vehicles "
        f"from {len(report.sources)} state directories (each vehicle also logs its peers' observations: "
        f"{report.duplicates} copies merged).", "",
        "| metric | value |", "|---|---|",
        f"| t_exp (every target observed once) | {t_exp} |",
        f"| idle_worst (longest gap of any target) | {m['idle_worst']} steps ({m['idle_worst_s']:g} s) |",
        f"| mean ECI (time average of the fleet's instantaneous ECI) | {_fmt(m['eci_mean'])} |",
        f"| worst ECI (one target, one gap) | {_fmt(m['eci_worst'])} |",
        f"| mean target utility | {_fmt(m['utility_mean'])} |",
        f"| worst target utility | {_fmt(m['utility_worst'])} |", "",
        "Every target counts as observed at the window start; the gap still open at the window end "
        "counts as idleness. Definitions: docs/MODEL.md.", "",
        "## Targets", "", "| target | observations | first [s] | last [s] | worst gap [s] |", "|---|---:|---:|---:|---:|",
    ]
    lines += [f"| {r['id']} | {r['observations']} | {_fmt(r['first_s'], 6)} | {_fmt(r['last_s'], 6)} | "
              f"{r['worst_gap_s']:g} |" for r in j["targets"]]
    lines += ["", "## Vehicles", "", "| vehicle | observations | distinct targets | first [s] | last [s] |",
              "|---|---:|---:|---:|---:|"]
    lines += [f"| {r['vehicle']} | {r['observations']} | {r['targets']} | {r['first_s']:g} | {r['last_s']:g} |"
              for r in j["vehicles"]]
    lines += ["", "## Sources", "", "| state directory | records | corrupt lines |", "|---|---:|---:|"]
    lines += [f"| {s['state_dir']} | {s['records'] if s['log_present'] else 'no log'} | {s['corrupt']} |"
              for s in j["sources"]]
    if report.unknown_targets:
        lines += ["", "Observations of targets not in the mission (skipped): "
                  + ", ".join(f"{k} ×{n}" for k, n in sorted(report.unknown_targets.items()))]
    if report.outside_window:
        lines += ["", f"{report.outside_window} observations fall outside the window and are not counted."]
    lines += ["", "![map](map.png)", "", "![idleness](idleness.png)", ""]
    return "\n".join(lines)


def with_added_zones(mission: Mission, zones: Sequence[NoFlyZone | Threat]) -> Mission:
    """``mission`` plus zones added during the flight (for the map); UsageError on a clashing id."""
    taken = {z.id for z in (*mission.no_fly_zones, *mission.threats)}
    for z in zones:
        if z.id in taken:
            raise UsageError("--add-nfz" if isinstance(z, NoFlyZone) else "--add-threat",
                             f"zone id {z.id!r} is already used in the mission or given twice")
        taken.add(z.id)
    return replace(mission, no_fly_zones=mission.no_fly_zones + tuple(z for z in zones if isinstance(z, NoFlyZone)),
                   threats=mission.threats + tuple(z for z in zones if isinstance(z, Threat)))


def write_report(report: Report, out: Path) -> list[Path]:
    """Write report.json, report.md, map.png and idleness.png into ``out``; GcsFailure if it can not."""
    try:
        from gcs import plots  # matplotlib is slow to import: only when files are written
    except ModuleNotFoundError as e:  # a vehicle-only install: the plots are the [gcs] extra
        raise GcsFailure(f"the report's plots need {e.name}, which is not installed: "
                         "pip install 'uav-fleet-planner[gcs]'") from None

    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = [out / "report.json", out / "report.md"]
        paths[0].write_text(json.dumps(report.as_json(), indent=2, allow_nan=False) + "\n")
        paths[1].write_text(markdown(report))
        paths += [plots.mission_map(report, out / "map.png"), plots.idleness(report, out / "idleness.png")]
    except OSError as e:
        raise GcsFailure(f"cannot write the report into {out}: {e.strerror or e}") from None
    return paths
