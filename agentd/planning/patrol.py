"""The fleet's patrol: a persistent cyclic plan every vehicle derives from the mission by itself.

Theory of operation. A receding window cannot discover a tour, so the patrol
planner first builds the fleet's *structure*: the targets split into one or
more groups, each with a closed route (a target may appear on it more than
once when its events are likely enough to deserve more frequent visits) and a
number of vehicles spaced evenly in time along it. In steady state a target
visited at phases ``φ`` of a route of cycle ``C`` flown by ``n`` vehicles sees
the gaps between consecutive ``φ mod (C/n)``; its mean ECI is the area under
its ECI over those gaps divided by ``C/n`` (docs/MODEL.md, "Patrol"). The
structure minimising that predicted mean ECI is chosen among: one route for
the whole fleet, and the base tour cut at its longest legs into 2..N routes
(clustered targets), vehicles allocated where they lower the prediction most,
then extra visits of the most likely targets inserted where they pay.

Everything is deterministic (the tour solver runs a fixed number of
iterations with a fixed seed) so every vehicle that knows the same mission,
the same members and the same start derives the same plan: the plan is shared
knowledge, not a message. ``schedule`` then tells each vehicle when its slot
completes each visit: slot ``s`` of a group completes route position ``j`` at
``origin + phase[j] + round(s·C/n) + m·C``. The origin and the slot order are
chosen so that the vehicles reach their slots as early as possible from where
they are (``Start``).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import Mapping, Sequence

from agentd.errors import PlanningError
from agentd.model.problem import Problem
from agentd.planning.tour import solve_tour

HEAVY_FACTOR = 2.0  # a target earns extra visits only if its ECI rate is at least this times the group's median
MAX_EXTRA = 3  # extra visits per heavy target
MAX_HEAVY = 32  # heavy targets examined per group (bounds the work for hundreds of targets)
ORIGIN_GRID = 24  # origins tried per group when placing the vehicles on their slots


@dataclass(frozen=True, kw_only=True)
class Start:
    """Where a vehicle is when the plan is made: free from step ``ready`` at target ``at`` (or ``position``)."""

    vehicle: int
    ready: int
    at: int | None = None  # target index it sits on (or will when its committed observation completes)
    steps_to: tuple[int, ...] = ()  # when ``at`` is None: steps from its position to every target


@dataclass(frozen=True, kw_only=True)
class Group:
    """One closed route and the vehicles flying it, evenly spaced in time."""

    route: tuple[int, ...]
    phase: tuple[int, ...]  # steps from the completion of route[0] to the completion of route[j]
    cycle: int  # steps for one vehicle to fly the route once
    vehicles: tuple[int, ...]  # in slot order
    origin: int  # step at which slot 0 completes route[0] (of some cycle)

    def offset(self, slot: int) -> int:
        return round(slot * self.cycle / len(self.vehicles))

    def scheduled(self, slot: int, j: int, not_before: int) -> int:
        """The first step >= ``not_before`` at which ``slot`` completes route position ``j``."""
        base = self.origin + self.phase[j] + self.offset(slot)
        return base + -((base - not_before) // self.cycle) * self.cycle  # ceil((not_before - base) / cycle) cycles on


@dataclass(frozen=True, kw_only=True)
class PatrolPlan:
    groups: tuple[Group, ...]
    predicted: float  # predicted steady-state mean ECI of the fleet (sum over targets, per step)
    first: tuple[tuple[int, int], ...] = ()  # (target, step its first visit completes), from the plan's starts

    def first_visits(self) -> dict[int, int]:
        """When each target's first visit under this plan completes (empty: the plan was not built from starts)."""
        return dict(self.first)

    def planned_gaps(self) -> dict[int, float]:
        """Each target's longest planned gap between two visits (steps), in steady state."""
        out: dict[int, float] = {}
        for g in self.groups:
            period = g.cycle / len(g.vehicles)
            seen: dict[int, list[float]] = {}
            for k, p in zip(g.route, g.phase):
                seen.setdefault(k, []).append(p % period)
            for k, ps in seen.items():
                ps.sort()
                out[k] = max([b - a for a, b in zip(ps, ps[1:])] + [ps[0] + period - ps[-1]])
        return out

    def slot(self, vehicle: int) -> tuple[Group, int] | None:
        for g in self.groups:
            if vehicle in g.vehicles:
                return g, g.vehicles.index(vehicle)
        return None


def eci_rate(problem: Problem, now: int) -> list[tuple[float, bool]]:
    """Each target's (event probability per step x cost, linear?) at step ``now``."""
    return [(m.p_at(now) * m.c, m.linear) for m in problem.utility.models]


def _area(rate: float, linear: bool, gap: float) -> float:
    """ECI accrued over one gap of ``gap`` steps, summed step by step (its time integral)."""
    return rate * gap ** 3 / 6.0 if linear else rate * gap * gap / 2.0


def _phases(problem: Problem, route: Sequence[int], margin: int = 0) -> tuple[list[int], int]:
    legs, t_obs = problem.leg_steps, problem.t_obs + margin  # margin: steps allowed per visit beyond the leg
    phase = [0]
    for a, b in zip(route, route[1:]):
        phase.append(phase[-1] + legs[a][b] + t_obs)
    cycle = phase[-1] + (legs[route[-1]][route[0]] if len(route) > 1 else 0) + t_obs
    return phase, max(1, cycle)


def predicted_cost(problem: Problem, route: Sequence[int], n: int, rates: Sequence[tuple[float, bool]],
                   margin: int = 0) -> float:
    """Steady-state mean ECI (per step) of the targets of ``route`` flown by ``n`` evenly spaced vehicles."""
    phase, cycle = _phases(problem, route, margin)
    period = cycle / n
    seen: dict[int, list[float]] = {}
    for k, p in zip(route, phase):
        seen.setdefault(k, []).append(p % period)
    total = 0.0
    for k, ps in seen.items():
        rate, linear = rates[k]
        ps.sort()
        gaps = [b - a for a, b in zip(ps, ps[1:])] + [ps[0] + period - ps[-1]]
        total += sum(_area(rate, linear, g) for g in gaps) / period
    return total


def _tour(problem: Problem, targets: Sequence[int]) -> list[int]:
    """A good closed route over ``targets`` in the fleet's step metric (metres break ties)."""
    if len(targets) <= 3:
        return list(targets)
    steps, metres = problem.leg_steps, problem.leg_m
    cost = [[steps[a][b] * 100_000 + int(round(metres[a][b] * 10)) for b in targets] for a in targets]
    return [targets[i] for i in solve_tour(cost)]


def _allocate(problem: Problem, routes: Sequence[Sequence[int]], n_vehicles: int,
              rates: Sequence[tuple[float, bool]], margin: int) -> tuple[list[int], float]:
    """Vehicles per route (each at least one), added one by one where they lower the prediction most."""
    counts = [1] * len(routes)
    costs = [predicted_cost(problem, r, 1, rates, margin) for r in routes]
    for _ in range(n_vehicles - len(routes)):
        gains = [costs[i] - predicted_cost(problem, r, counts[i] + 1, rates, margin) for i, r in enumerate(routes)]
        best = max(range(len(routes)), key=lambda i: (gains[i], -i))
        counts[best] += 1
        costs[best] -= gains[best]
    return counts, sum(costs)


def _extra_visits(problem: Problem, route: list[int], n: int, rates: Sequence[tuple[float, bool]],
                  margin: int) -> tuple[list[int], float]:
    """Insert extra visits of the most likely targets wherever they lower the predicted cost."""
    best_cost = predicted_cost(problem, route, n, rates, margin)
    weights = sorted(rates[k][0] for k in set(route))
    median = weights[len(weights) // 2] if weights else 0.0
    heavy = sorted({k for k in route if rates[k][0] >= HEAVY_FACTOR * median > 0},
                   key=lambda k: (-rates[k][0], k))[:MAX_HEAVY]
    for k in heavy:
        for _ in range(MAX_EXTRA):
            found: tuple[float, int] | None = None
            for pos in range(len(route)):
                if route[pos] == k or route[(pos + 1) % len(route)] == k:
                    continue
                trial = route[:pos + 1] + [k] + route[pos + 1:]
                cost = predicted_cost(problem, trial, n, rates, margin)
                if cost < best_cost - 1e-15 and (found is None or cost < found[0]):
                    found = (cost, pos)
            if found is None:
                break
            best_cost, pos = found
            route = route[:pos + 1] + [k] + route[pos + 1:]
    return route, best_cost


_structures: "weakref.WeakKeyDictionary[Problem, dict]" = weakref.WeakKeyDictionary()


def structure(problem: Problem, targets: Sequence[int], n_vehicles: int, now: int,
              margin: int = 0) -> tuple[list[list[int]], list[int], float]:
    """The routes, vehicles per route and predicted mean ECI of the best structure found.

    A pure function of its arguments, memoised per problem: vehicles simulated
    in one process (the batch simulator) share the work.
    """
    if n_vehicles < 1:
        raise PlanningError("a patrol needs at least one vehicle")
    targets = sorted(targets)
    if not targets:
        return [], [], 0.0
    rates = eci_rate(problem, now)
    memo = _structures.setdefault(problem, {})
    key = (tuple(targets), n_vehicles, tuple(rates), margin)
    if key not in memo:
        memo[key] = _search(problem, targets, n_vehicles, rates, margin)
    routes, counts, cost = memo[key]
    return [list(r) for r in routes], list(counts), cost


def _search(problem: Problem, targets: list[int], n_vehicles: int,
            rates: Sequence[tuple[float, bool]], margin: int) -> tuple[list[list[int]], list[int], float]:
    base = _tour(problem, targets)
    candidates: list[tuple[float, int, list[list[int]], list[int]]] = []
    legs = problem.leg_steps
    edges = sorted(range(len(base)), key=lambda i: (-legs[base[i]][base[(i + 1) % len(base)]], i))
    for m in range(1, min(n_vehicles, len(base)) + 1):
        if m == 1:
            routes = [base]
        else:
            cuts = sorted(edges[:m])  # cut after these positions
            pieces = [base[cuts[i] + 1:cuts[i + 1] + 1] for i in range(m - 1)]
            pieces.append(base[cuts[-1] + 1:] + base[:cuts[0] + 1])
            routes = [_tour(problem, p) for p in pieces if p]
        counts, cost = _allocate(problem, routes, n_vehicles, rates, margin)
        improved = [_extra_visits(problem, list(r), c, rates, margin) for r, c in zip(routes, counts)]
        routes = [r for r, _ in improved]
        cost = sum(c for _, c in improved)
        candidates.append((cost, m, routes, counts))
    cost, _, routes, counts = min(candidates, key=lambda c: (c[0], c[1]))
    return routes, counts, cost


def _steps_from(problem: Problem, start: Start) -> Sequence[int]:
    return problem.leg_steps[start.at] if start.at is not None else start.steps_to


def _join(problem: Problem, route: Sequence[int], phase: Sequence[int], cycle: int, origin: int, offset: int,
          start: Start) -> tuple[int, int]:
    """Where and when a vehicle from ``start`` first completes a visit of its slot: (route position, step)."""
    steps = _steps_from(problem, start)
    best: tuple[int, int] | None = None
    for j, k in enumerate(route):
        ready = start.ready + (0 if start.at == k else steps[k]) + problem.t_obs
        base = origin + phase[j] + offset
        t = base + max(0, math.ceil((ready - base) / cycle)) * cycle
        if best is None or t < best[1]:
            best = (j, t)
    assert best is not None
    return best


def _first_visits(problem: Problem, g: Group, starts: Mapping[int, Start]) -> dict[int, int]:
    """The step at which each of the group's targets is first visited, its vehicles joining their slots from ``starts``."""
    first: dict[int, int] = {}
    for s, v in enumerate(g.vehicles):
        j0, t0 = _join(problem, g.route, g.phase, g.cycle, g.origin, g.offset(s), starts[v])
        for j, k in enumerate(g.route):
            t = t0 + (g.phase[j] - g.phase[j0]) % g.cycle
            if t < first.get(k, t + 1):
                first[k] = t
    return first


def _transient(problem: Problem, g: Group, starts: Mapping[int, Start], since: Sequence[int],
               rates: Sequence[tuple[float, bool]]) -> tuple[float, int]:
    """ECI the group's targets accrue until their first visit (each since its last observation), and the latest first visit."""
    first = _first_visits(problem, g, starts)
    cost = sum(_area(*rates[k], t - since[k]) for k, t in first.items())
    return cost, max(first.values())


def plan_patrol(problem: Problem, starts: Mapping[int, Start], now: int,
                targets: Sequence[int] | None = None, last_obs: Sequence[int] | None = None,
                margin: int = 0) -> PatrolPlan:
    """The whole fleet's patrol from the vehicles' ``starts`` (deterministic: same inputs, same plan).

    ``last_obs`` (each target's last observation step, shared by the fleet)
    lets the slots be placed so that the longest-neglected targets come first.
    ``margin`` steps per visit beyond the leg and the observation are planned
    for what flight does not model: a real autopilot's upload, acceleration and
    turn, and departures that wait for the next decision epoch (0 in the batch
    simulator, whose flight is exact).
    """
    since = list(last_obs) if last_obs is not None else [now] * problem.n
    vids = sorted(starts)
    routes, counts, predicted = structure(problem, range(problem.n) if targets is None else targets, len(vids), now,
                                          margin)
    rates = eci_rate(problem, now)
    # vehicles to routes: repeatedly the closest (vehicle, route) pair whose route still needs vehicles
    need = list(counts)
    members: list[list[int]] = [[] for _ in routes]
    free = list(vids)
    while free and any(need):
        best = None
        for v in free:
            steps = _steps_from(problem, starts[v])
            for i, r in enumerate(routes):
                if need[i]:
                    d = min(0 if starts[v].at == k else steps[k] for k in r) + starts[v].ready
                    if best is None or (d, v, i) < best:
                        best = (d, v, i)
        assert best is not None
        _, v, i = best
        members[i].append(v)
        need[i] -= 1
        free.remove(v)
    groups = []
    for route, vs in zip(routes, members):
        phase, cycle = _phases(problem, route, margin)
        n = len(vs)
        period = max(1, cycle // n)
        tries = sorted({now + (i * period) // ORIGIN_GRID for i in range(min(ORIGIN_GRID, period))})
        best_group: tuple[tuple[float, int], int, Group] | None = None
        for r in range(n):
            order = tuple(vs[(i + r) % n] for i in range(n))
            for origin in tries:
                g = Group(route=tuple(route), phase=tuple(phase), cycle=cycle, vehicles=order, origin=origin)
                total = _transient(problem, g, starts, since, rates)
                if best_group is None or (total, origin) < best_group[:2]:
                    best_group = (total, origin, g)
        assert best_group is not None
        groups.append(best_group[2])
    first: dict[int, int] = {}
    for g in groups:
        for k, t in _first_visits(problem, g, starts).items():
            first[k] = min(t, first.get(k, t))
    return PatrolPlan(groups=tuple(groups), predicted=predicted, first=tuple(sorted(first.items())))


def next_visit(problem: Problem, plan: PatrolPlan, start: Start, *, after: int | None = None,
               slack: int = 0) -> tuple[int, int, int] | None:
    """The vehicle's next visit on its slot: (route position, target, scheduled completion step).

    ``after`` is the route position it completed last (None: join the slot);
    a visit it can reach no later than ``slack`` steps after its scheduled
    time is kept (it flies late), otherwise it moves on to the next one.
    """
    found = plan.slot(start.vehicle)
    if found is None:
        return None
    g, s = found
    steps = _steps_from(problem, start)
    m = len(g.route)
    order = range(m) if after is None else [(after + 1 + i) % m for i in range(m)]
    best = None
    for j in order:
        k = g.route[j]
        ready = start.ready + (0 if start.at == k else steps[k]) + problem.t_obs
        t = g.scheduled(s, j, ready - slack)
        if after is not None:
            return j, k, max(t, ready)  # the next position on the route, late if it must be
        if best is None or t < best[2]:
            best = (j, k, t)
    return best
