"""What a fleet did over a window, read from its own records: observations, commitments, counters.

Shared by the field-link tests and ``bench/bench_field_links.py``. Everything
comes from what the daemons write and answer (each vehicle's
``observations.jsonl``, the ``commitment.start`` / ``commitment.end`` lines of
its log, its status reply), never from inside the processes.
"""

from __future__ import annotations

import asyncio
import json
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from sitl.fleet.launcher import Fleet, query_status

COMMIT = re.compile(r"commitment\.(start|end) target=(\S+) t=([0-9.]+)")
VIOLATION = "timing.assumption_violated"
COUNTERS = ("epochs", "rounds", "rounds_timed_out", "incomplete", "host_preempted")


def own_observations(fleet: Fleet) -> list[tuple[int, str, float]]:
    """(vehicle, target, mission t) of every observation each vehicle made itself, sorted by t."""
    out = []
    for vid in fleet.vehicles:
        path = fleet.state_dir(vid) / "observations.jsonl"
        if not path.exists():
            continue
        for line in path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except ValueError:
                continue  # a line being written as we read
            if isinstance(rec, dict) and rec.get("vehicle") == vid:
                out.append((vid, str(rec.get("target")), float(rec.get("t", 0.0))))
    return sorted(out, key=lambda o: o[2])


def commitment_intervals(fleet: Fleet, now: float) -> dict[str, list[tuple[float, float, int]]]:
    """Per target, the (start, end, vehicle) intervals of every daemon's commitments, from the logs."""
    out: dict[str, list[tuple[float, float, int]]] = {}
    for vid in fleet.vehicles:
        open_: dict[str, float] = {}
        for kind, target, t in COMMIT.findall(fleet.log(f"agentd-{vid}")):
            if kind == "start":
                open_[target] = float(t)
            elif target in open_:
                out.setdefault(target, []).append((open_.pop(target), float(t), vid))
        for target, start in open_.items():
            out.setdefault(target, []).append((start, now, vid))
    return out


def double_commitments(fleet: Fleet, now: float, *, after: float = 0.0) -> list[str]:
    """Every overlap of two vehicles' commitment intervals to one target that lasts past mission time ``after``."""
    found = []
    for target, spans in commitment_intervals(fleet, now).items():
        spans = sorted(spans)
        for i, (s1, e1, v1) in enumerate(spans):
            for s2, e2, v2 in spans[i + 1:]:
                if s2 >= e1 - 1e-6:
                    break
                if v1 != v2 and min(e1, e2) > after:
                    found.append(f"{target}: vehicle {v1} ({s1:.1f}-{e1:.1f}) and {v2} ({s2:.1f}-{e2:.1f})")
    return found


def longest_gap(observations: Iterable[tuple[int, str, float]], targets: Iterable[str], start: float,
                end: float) -> tuple[str, float]:
    """The target left unobserved longest within [start, end] (mission s), and for how long."""
    times: dict[str, list[float]] = {t: [] for t in targets}
    for _, target, t in observations:
        if target in times and start <= t <= end:
            times[target].append(t)
    worst = ("", 0.0)
    for target, ts in times.items():
        points = [start, *sorted(ts), end]
        gap = max(b - a for a, b in zip(points, points[1:]))
        if gap > worst[1]:
            worst = (target, gap)
    return worst


def statuses(fleet: Fleet, *, attempts: int = 3, timeout: float = 1.5) -> dict[int, dict[str, Any]]:
    """Every daemon's status, asking again (a fresh session may miss a peer) until all answered or attempts run out."""
    got: dict[int, dict[str, Any]] = {}
    for _ in range(attempts):
        got.update(asyncio.run(query_status(fleet, timeout=timeout)))
        if set(got) >= set(fleet.vehicles):
            break
    return got


@dataclass
class Snapshot:
    """Counters of every daemon at one instant (mission time ``t``)."""

    t: float
    counters: dict[int, dict[str, int]] = field(default_factory=dict)
    violations: dict[int, int] = field(default_factory=dict)
    preempted: dict[int, dict[str, int]] = field(default_factory=dict)  # host_preempted per intention (status)

    @classmethod
    def take(cls, fleet: Fleet) -> "Snapshot":
        st = statuses(fleet)
        snap = cls(t=fleet.mission_time())
        for vid in fleet.vehicles:
            counters = st.get(vid, {}).get("counters", {})
            snap.counters[vid] = {k: int(counters.get(k, 0)) for k in COUNTERS}
            snap.violations[vid] = fleet.log(f"agentd-{vid}").count(VIOLATION)
            intentions = st.get(vid, {}).get("timing", {}).get("intentions", {})
            snap.preempted[vid] = {name: int(t.get("host_preempted", 0)) for name, t in intentions.items()
                                   if isinstance(t, dict)}
        return snap


@dataclass
class Window:
    """What the fleet did between two snapshots."""

    start: Snapshot
    end: Snapshot
    wall_s: float
    observations: list[tuple[int, str, float]]

    def total(self, name: str) -> int:
        return sum(max(0, self.end.counters[v][name] - self.start.counters[v].get(name, 0)) for v in self.end.counters)

    def summary(self, vehicles: int) -> dict[str, Any]:
        """The figures of one run: observations per wall minute (and per vehicle), epochs and rounds lost."""
        epochs, rounds = self.total("epochs"), self.total("rounds")
        obs = len(self.observations)
        return {
            "wall_s": round(self.wall_s, 1),
            "mission_s": round(self.end.t - self.start.t, 1),
            "observations": obs,
            "obs_per_min": round(obs * 60.0 / self.wall_s, 1),
            "obs_per_vehicle_min": round(obs * 60.0 / self.wall_s / vehicles, 2),
            "epochs": epochs,
            "incomplete": self.total("incomplete"),
            "incomplete_pct": round(100.0 * self.total("incomplete") / epochs, 1) if epochs else None,
            "rounds": rounds,
            "rounds_timed_out": self.total("rounds_timed_out"),
            "timed_out_pct": round(100.0 * self.total("rounds_timed_out") / rounds, 1) if rounds else None,
            "assumption_violated": sum(self.end.violations[v] - self.start.violations.get(v, 0)
                                       for v in self.end.violations),
            # over budget only by the host's run-queue wait (counted by the daemons; their warnings are rate-limited)
            "host_preempted": self.total("host_preempted"),
            "host_preempted_by_intention": self.preempted_by_intention(),
        }

    def preempted_by_intention(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v, end in self.end.preempted.items():
            start = self.start.preempted.get(v, {})
            for name, n in end.items():
                out[name] = out.get(name, 0) + max(0, n - start.get(name, 0))
        return {k: n for k, n in sorted(out.items()) if n}


def measure(fleet: Fleet, seconds: float, *, progress: Callable[[str], None] | None = None,
            alive: Callable[[], None] | None = None) -> Window:
    """Snapshot, let the fleet fly ``seconds`` of wall time (reporting every few seconds), snapshot again."""
    start = Snapshot.take(fleet)
    t0 = time.monotonic()
    while (left := seconds - (time.monotonic() - t0)) > 0:
        time.sleep(min(5.0, left))
        if alive is not None:
            alive()
        if progress is not None:
            seen = [o for o in own_observations(fleet) if o[2] >= start.t]
            progress(f"{time.monotonic() - t0:5.0f}/{seconds:.0f} s  observations {len(seen)}")
    end = Snapshot.take(fleet)
    obs = [o for o in own_observations(fleet) if start.t <= o[2] <= end.t]
    # the wall time the observations were counted over (the snapshots' own query time included)
    return Window(start=start, end=end, wall_s=(end.t - start.t) / fleet.speedup, observations=obs)


def wait_flying(fleet: Fleet, timeout: float, *, line: str = "commitment.start") -> bool:
    """True once every daemon has logged ``line`` (by default a first commitment: it is up and negotiating)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all(line in fleet.log(f"agentd-{v}") for v in fleet.vehicles):
            return True
        for v in fleet.vehicles:
            if fleet.agents[v].poll() is not None:
                raise RuntimeError(f"agentd {v} exited: {fleet.log(f'agentd-{v}')[-1500:]}")
        time.sleep(0.5)
    return False
