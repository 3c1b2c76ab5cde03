"""A run's mission as it changes: the scheduled events applied, in order, to the base mission.

Theory of operation. ``build_timeline`` resolves every event against the
horizon, sorts them by step (stable), and applies them one after the other to
the mission, each building a new ``Mission`` (``dataclasses.replace``); events
of one step form one ``Revision`` with its own ``Problem`` (a FreeSpace
scenario switches to ``Geometry`` when a zone appears). The random choices
(which targets, where new ones go, the band's place) come from the run's seed
alone, never from the flight, so every strategy flies the same schedule.
Target ids are stable; the timeline's *catalogue* lists every target that
exists at some point, with its lifetime and its true event model over the
whole run, which is what the metrics need (``agentd.model.metrics`` spans).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import groupby
from typing import Sequence

import numpy as np

from agentd.errors import MissionError
from agentd.model.eci import EventModel
from agentd.model.geometry import Geometry
from agentd.model.mission import NoFlyZone, PiecewiseRate, Point, Target, Threat, Vehicle
from agentd.model.problem import Problem
from sitl.batch.band import band
from sitl.batch.errors import ScenarioError
from sitl.batch.events import (
    Event,
    PrioritiesSwapped,
    RatesChanged,
    TargetsAdded,
    TargetsRemoved,
    VehicleJoined,
    VehicleLost,
    ZoneAppeared,
)

_PLACEMENT_TRIES = 10_000


@dataclass(frozen=True, kw_only=True)
class Revision:
    """What changes at ``step``: the new planning problem, the vehicles lost and joined, the events applied."""

    step: int
    problem: Problem
    lost: frozenset[int]
    joined: frozenset[int]
    events: tuple[str, ...]


@dataclass(frozen=True, kw_only=True)
class Timeline:
    """The base problem, its revisions in step order, and the catalogue of every target and vehicle of the run."""

    base: Problem
    revisions: tuple[Revision, ...]
    ids: tuple[str, ...]  # every target that exists at some point, base targets first, in mission order
    positions: tuple[Point, ...]
    spans: tuple[tuple[int, int | None], ...]  # (first step it exists, removal step or None)
    models: tuple[EventModel, ...]  # its true event model over the whole run
    vehicles: tuple[int, ...]  # every vehicle that flies at some point, sorted
    homes: dict[int, Point]

    def __post_init__(self) -> None:
        n = len(self.ids)
        if not len(self.positions) == len(self.spans) == len(self.models) == n or len(set(self.ids)) != n:
            raise ValueError("a timeline needs one distinct id, position, span and model per target")
        if any(r is not None and r < a for a, r in self.spans):
            raise ValueError("a target cannot be removed before it appears")
        steps = [r.step for r in self.revisions]
        if steps != sorted(set(steps)) or set(self.homes) != set(self.vehicles):
            raise ValueError("revisions must be in strictly increasing steps, and every vehicle needs a home")

    @property
    def index(self) -> dict[str, int]:
        return {tid: k for k, tid in enumerate(self.ids)}


def static_timeline(problem: Problem) -> Timeline:
    """The timeline of a run without events: the problem's own targets, all the run long."""
    return Timeline(base=problem, revisions=(), ids=problem.ids, positions=problem.positions,
                    spans=tuple((0, None) for _ in problem.ids), models=problem.utility.models,
                    vehicles=tuple(sorted(problem.homes)), homes=dict(problem.homes))


@dataclass
class _Entry:
    """Catalogue bookkeeping for one target while the timeline is built."""

    position: Point
    born: int
    removed: int | None
    starts: list[int]
    p: list[float]  # probability per step of each piece
    linear: bool
    c: float


class _Builder:
    """Applies events to the mission one by one, keeping the catalogue up to date."""

    def __init__(self, problem: Problem, seed: int) -> None:
        self.base = problem
        self.mission = problem.mission
        self.rng = np.random.default_rng([seed, 7])  # a stream of its own: the scenario's draws stay as they are
        self.catalogue: dict[str, _Entry] = {}
        for t, m in zip(problem.mission.targets, problem.utility.models):
            self.catalogue[t.id] = _Entry(position=t.position, born=0, removed=None, starts=list(m.starts),
                                          p=list(m.p), linear=m.linear, c=m.c)
        self.homes = dict(problem.homes)
        self.lost: set[int] = set()
        self.joined: set[int] = set()

    def _map(self) -> Geometry:
        """The current map, for placement and reachability checks."""
        return Geometry.from_mission(self.mission)

    def _set_rate(self, tid: str, step: int, per_second: float) -> Target:
        m = self.mission
        if per_second > 1.0 / m.step_s:
            raise ScenarioError(f"P_E {per_second:g} of {tid} is above 1 / step_s = {1.0 / m.step_s:g} per second")
        e = self.catalogue[tid]
        keep = [i for i, s in enumerate(e.starts) if s < step] or [0]
        e.starts = [e.starts[i] for i in keep] + ([step] if step > 0 else [])
        e.p = [e.p[i] for i in keep][: len(e.starts) - 1] + [per_second * m.step_s]
        # the fleet plans with the new rate from now on, as after an operator's mission update
        return replace(m.target(tid), p_e=PiecewiseRate(starts=(0.0,), values=(per_second,)))

    def apply(self, event: Event, step: int) -> None:
        m = self.mission
        live = [v.id for v in m.vehicles]
        if isinstance(event, VehicleLost):
            vid = max(live) if event.vehicle is None else event.vehicle
            if vid not in live:
                raise ScenarioError(f"{event.spec()}: vehicle {vid} is not flying at step {step} (flying: {live})")
            if len(live) == 1:
                raise ScenarioError(f"{event.spec()}: it would leave no vehicle flying")
            self.lost.add(vid)
            self.mission = replace(m, vehicles=tuple(v for v in m.vehicles if v.id != vid))
        elif isinstance(event, VehicleJoined):
            vid = max(self.homes) + 1 if event.vehicle is None else event.vehicle
            if vid in self.homes or vid > 255:
                raise ScenarioError(f"{event.spec()}: vehicle id {vid} is taken in this run or above 255")
            home = self.base.mission.vehicles[0].home if event.home is None else event.home
            if not self._map().is_free(home):
                raise ScenarioError(f"{event.spec()}: home {home} is outside the ROI or inside a no-fly zone")
            self.homes[vid] = home
            self.joined.add(vid)
            self.mission = replace(m, vehicles=(*m.vehicles, Vehicle(id=vid, home=home)))
        elif isinstance(event, TargetsAdded):
            self._add(event, step)
        elif isinstance(event, TargetsRemoved):
            self._remove(event, step)
        elif isinstance(event, ZoneAppeared):
            self._zone(event)
        elif isinstance(event, RatesChanged):
            changed = {}
            for tid, v in event.rates:
                if tid not in {t.id for t in m.targets}:
                    raise ScenarioError(f"{event.spec()}: no target {tid!r} at step {step}")
                changed[tid] = self._set_rate(tid, step, v)
            self.mission = replace(m, targets=tuple(changed.get(t.id, t) for t in m.targets))
        elif isinstance(event, PrioritiesSwapped):
            self._swap(event, step)
        else:
            raise ScenarioError(f"unknown event {event!r}")

    def _amount(self, count: int, share: float) -> int:
        return count if count else max(1, round(share * len(self.mission.targets)))

    def _add(self, event: TargetsAdded, step: int) -> None:
        m = self.mission
        n = self._amount(event.count, event.share)
        if len(self.catalogue) + n > 1000:
            raise ScenarioError(f"{event.spec()}: more than 1000 targets in one run")
        rates = sorted(t.p_e.at(step * m.step_s) for t in m.targets)
        rate = rates[(len(rates) - 1) // 2]  # the median target's P_E (an existing value)
        xs = [p[0] for p in m.roi]
        ys = [p[1] for p in m.roi]
        free = self._map()
        new: list[Target] = []
        names = (f"t{j}" for j in range(1, 10_000) if f"t{j}" not in self.catalogue)
        for _ in range(n):
            for _try in range(_PLACEMENT_TRIES):
                p = (float(self.rng.uniform(min(xs), max(xs))), float(self.rng.uniform(min(ys), max(ys))))
                if free.is_free(p) and all(free.reachable(p, t.position) for t in m.targets[:1]):
                    break
            else:
                raise ScenarioError(f"{event.spec()}: found no free place for a new target")
            tid = next(names)
            target = Target(id=tid, position=p, p_e=PiecewiseRate(starts=(0.0,), values=(rate,)),
                            cost=m.targets[0].cost)
            model = EventModel.from_target(target, m.step_s)
            self.catalogue[tid] = _Entry(position=p, born=step, removed=None, starts=[0], p=[model.p[0]],
                                         linear=model.linear, c=model.c)
            new.append(target)
        self.mission = replace(m, targets=(*m.targets, *new))

    def _remove(self, event: TargetsRemoved, step: int) -> None:
        m = self.mission
        present = [t.id for t in m.targets]
        if event.ids:
            missing = [i for i in event.ids if i not in present]
            if missing:
                raise ScenarioError(f"{event.spec()}: no target {', '.join(missing)} at step {step}")
            gone = set(event.ids)
        else:
            n = self._amount(event.count, event.share)
            if n >= len(present):
                raise ScenarioError(f"{event.spec()}: removing {n} of {len(present)} targets would leave none")
            gone = {present[i] for i in self.rng.choice(len(present), size=n, replace=False).tolist()}
        if len(gone) >= len(present):
            raise ScenarioError(f"{event.spec()}: it would leave no target")
        for tid in gone:
            self.catalogue[tid].removed = step
        self.mission = replace(m, targets=tuple(t for t in m.targets if t.id not in gone))

    def _zone(self, event: ZoneAppeared) -> None:
        m = self.mission
        taken = {z.id for z in (*m.no_fly_zones, *m.threats)}
        polygons = [event.polygon] if event.polygon is not None else band(m, self.rng)
        ids = (f"{event.kind}{j}" for j in range(1, 10_000) if f"{event.kind}{j}" not in taken)
        if event.kind == "nfz":
            zones = tuple(NoFlyZone(id=next(ids), polygon=p) for p in polygons)
            self.mission = replace(m, no_fly_zones=(*m.no_fly_zones, *zones))
        else:
            threats = tuple(Threat(id=next(ids), polygon=p, penalty=event.penalty) for p in polygons)
            self.mission = replace(m, threats=(*m.threats, *threats))
        try:
            free = self._map()
        except (ValueError, MissionError) as e:
            raise ScenarioError(f"{event.spec()}: {e}") from None
        first = m.targets[0].position
        for t in m.targets:
            if not free.is_free(t.position) or not free.reachable(first, t.position):
                raise ScenarioError(f"{event.spec()}: target {t.id} would be inside the zone or cut off")
        for v in self.mission.vehicles:
            if not free.is_free(v.home) or not free.reachable(first, v.home):
                raise ScenarioError(f"{event.spec()}: vehicle {v.id}'s home would be inside the zone or cut off")

    def _swap(self, event: PrioritiesSwapped, step: int) -> None:
        """Reverse the targets' P_E ranking: the i-th lowest takes the i-th highest value (ties broken by the seed).

        With a few high targets among equal ones (``priority``) the high ones
        become normal and as many normal ones, chosen by the seed, become
        high. When every target is alike, ``count`` of them rise ten-fold.
        """
        m = self.mission
        ids = [t.id for t in m.targets]
        rates = [t.p_e.at(step * m.step_s) for t in m.targets]
        tiebreak = self.rng.permutation(len(ids)).tolist()
        if max(rates) > min(rates) * (1 + 1e-9):
            if event.count is not None:
                raise ScenarioError(f"{event.spec()}: a count only applies when every target has the same P_E")
            order = sorted(range(len(ids)), key=lambda k: (rates[k], tiebreak[k]))
            values = sorted(rates, reverse=True)
            new = {ids[k]: values[i] for i, k in enumerate(order)}
        elif rates[0] > 0:
            count = event.count or max(1, round(0.15 * len(ids)))
            if count > len(ids):
                raise ScenarioError(f"{event.spec()}: cannot raise {count} of {len(ids)} targets")
            raised = {ids[k] for k in sorted(range(len(ids)), key=lambda k: tiebreak[k])[:count]}
            new = {tid: 10 * rates[0] for tid in raised}
        else:
            raise ScenarioError(f"{event.spec()}: every target has P_E 0; nothing to swap")
        changed = {tid: self._set_rate(tid, step, v) for tid, v in new.items() if v != rates[ids.index(tid)]}
        self.mission = replace(m, targets=tuple(changed.get(t.id, t) for t in m.targets))


def build_timeline(problem: Problem, events: Sequence[Event], *, seed: int, horizon: int) -> Timeline:
    """Apply ``events`` to ``problem``'s mission over a run of ``horizon`` steps with seed ``seed``."""
    if not events:
        return static_timeline(problem)
    timed = sorted(((e.when.resolve(horizon), i, e) for i, e in enumerate(events)), key=lambda x: (x[0], x[1]))
    b = _Builder(problem, seed)
    revisions: list[Revision] = []
    geometry, zones = problem.geometry, (problem.mission.no_fly_zones, problem.mission.threats)
    for step, group in groupby(timed, key=lambda x: x[0]):
        b.lost, b.joined = set(), set()
        applied = []
        for _, _, event in group:
            b.apply(event, step)
            applied.append(event.spec())
        now_zones = (b.mission.no_fly_zones, b.mission.threats)
        if now_zones != zones:  # a new map; otherwise keep the geometry (and its leg cache)
            geometry, zones = Geometry.from_mission(b.mission), now_zones
        b.mission = replace(b.mission, revision=b.mission.revision + 1)
        revisions.append(Revision(step=step, problem=Problem(b.mission, geometry), lost=frozenset(b.lost),
                                  joined=frozenset(b.joined), events=tuple(applied)))
    cat = b.catalogue
    return Timeline(
        base=problem,
        revisions=tuple(revisions),
        ids=tuple(cat),
        positions=tuple(e.position for e in cat.values()),
        spans=tuple((e.born, e.removed) for e in cat.values()),
        models=tuple(EventModel(starts=tuple(e.starts), p=tuple(e.p), linear=e.linear, c=e.c) for e in cat.values()),
        vehicles=tuple(sorted(b.homes)),
        homes=dict(sorted(b.homes.items())),
    )
