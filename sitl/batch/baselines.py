"""Two baseline strategies for the batch simulator: a cyclic TSP patrol and a greedy heuristic.

Theory of operation. Both implement ``sitl.batch.Strategy`` and plan nothing:
they show where DSA stands between a simple heuristic and a near-optimal cyclic
patrol (docs/MODEL.md, "The reference experiment"): the looping waypoint mission (DO_JUMP)
PX4 and ArduPilot users fly.

- ``TspCycleStrategy`` builds once one good closed tour of every target
  (nearest neighbour from every start, then 2-opt and Or-opt to convergence;
  deterministic), and spaces the vehicles evenly along it *in time*: vehicle
  ``i`` gets the starting target whose tour phase, less the time it needs to
  get there from home, is closest to ``i × cycle / N``. Each vehicle then
  cycles the tour forever, so in steady state every target is revisited every
  ``cycle / N`` steps. Its repair after a scheduled event (``reconfigure``)
  is what an operator would do by uploading a new loop mission, with global
  knowledge: a new tour over the current targets and map, and the surviving
  vehicles re-spaced evenly on it from where they are (each finishes the
  visit it is on first), so the revisit period becomes ``cycle / N_live``.
- ``GreedyStrategy`` sends each free vehicle (in id order) to the target with
  the best idleness gained per step spent, ``(now − last_obs + travel) /
  (travel + t_obs)``, among the targets nobody else is committed to.

Leg times are whole steps (``Problem.leg_steps``: a partial step counts as one),
as the simulator flies them, so the itineraries' ``arrive``/``done`` match it.
"""

from __future__ import annotations

from itertools import permutations
from typing import Mapping, Sequence

from agentd.model.problem import Problem
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from sitl.batch.simulator import NegotiationStats

_EPS = 1e-9


def tour_length(dist: Sequence[Sequence[float]], tour: Sequence[int]) -> float:
    """Length of the closed tour ``tour`` under the matrix ``dist``."""
    return sum(dist[a][b] for a, b in zip(tour, [*tour[1:], tour[0]])) if len(tour) > 1 else 0.0


def _nearest_neighbour(dist: Sequence[Sequence[float]], start: int) -> list[int]:
    n = len(dist)
    tour, left = [start], set(range(n)) - {start}
    while left:
        here = tour[-1]
        nxt = min(left, key=lambda k: (dist[here][k], k))
        tour.append(nxt)
        left.remove(nxt)
    return tour


def _two_opt(dist: Sequence[Sequence[float]], tour: list[int]) -> bool:
    """One first-improvement 2-opt sweep (reverse a segment); True if the tour changed."""
    n = len(tour)
    improved = False
    for i in range(n - 1):
        a, b = tour[i], tour[i + 1]
        for j in range(i + 2, n if i > 0 else n - 1):
            c, d = tour[j], tour[(j + 1) % n]
            if dist[a][c] + dist[b][d] < dist[a][b] + dist[c][d] - _EPS:
                tour[i + 1:j + 1] = reversed(tour[i + 1:j + 1])
                a, b = tour[i], tour[i + 1]
                improved = True
    return improved


def _or_opt(dist: Sequence[Sequence[float]], tour: list[int]) -> bool:
    """Move one segment of 1-3 targets (either way round) elsewhere; True on the first improvement."""
    n = len(tour)
    for size in (1, 2, 3):
        if n < size + 3:
            break
        for i in range(n):
            seg = [tour[(i + s) % n] for s in range(size)]
            prev, nxt = tour[(i - 1) % n], tour[(i + size) % n]
            removed = dist[prev][seg[0]] + dist[seg[-1]][nxt] - dist[prev][nxt]
            rest = [tour[(i + size + s) % n] for s in range(n - size)]
            for j in range(len(rest) - 1):
                p, q = rest[j], rest[j + 1]
                for piece in (seg, seg[::-1]):
                    added = dist[p][piece[0]] + dist[piece[-1]][q] - dist[p][q]
                    if added < removed - _EPS:
                        tour[:] = rest[:j + 1] + piece + rest[j + 1:]
                        return True
    return False


def good_tour(dist: Sequence[Sequence[float]]) -> list[int]:
    """A short closed tour of every node: best of NN-from-every-start after 2-opt + Or-opt, rotated to start at 0."""
    n = len(dist)
    if n <= 3:
        return list(range(n))
    best: list[int] | None = None
    best_len = float("inf")
    for start in range(n):
        tour = _nearest_neighbour(dist, start)
        while _two_opt(dist, tour) or _or_opt(dist, tour):
            pass
        length = tour_length(dist, tour)
        if length < best_len - _EPS:
            best, best_len = tour, length
    assert best is not None
    zero = best.index(0)
    return best[zero:] + best[:zero]


def _timed(problem: Problem, vid: int, now: int, start_steps: int, targets: Sequence[int]) -> Itinerary:
    """A committed itinerary visiting ``targets`` in order, the first reached after ``start_steps``."""
    visits: list[Visit] = []
    time, prev = now, -1
    for k in targets:
        arrive = time + (start_steps if prev < 0 else problem.leg_steps[prev][k])
        done = arrive + problem.t_obs
        visits.append(Visit(target=k, arrive=arrive, done=done))
        time, prev = done, k
    return Itinerary(vehicle=vid, visits=tuple(visits), committed=bool(visits))


def _steps_to(problem: Problem, sit: VehicleSituation) -> list[int]:
    if sit.at_target is not None:
        return problem.leg_steps[sit.at_target]
    return problem.legs_from(sit.position)[1]


class TspCycleStrategy:
    """Vehicles evenly spaced (in time) on one good closed tour, each cycling it forever."""

    name = "tsp-cycle"

    def __init__(self, problem: Problem, *, lookahead: int = 3) -> None:
        if lookahead < 1:
            raise ValueError(f"lookahead must be >= 1 visit, got {lookahead}")
        self.lookahead = lookahead
        self.stats = NegotiationStats()
        self._tour(problem)
        pb = problem
        approach = {vid: [pb.steps_for(pb.home_m[vid][k]) + pb.t_obs for k in self.tour] for vid in sorted(pb.homes)}
        self.starts = self._spread(approach)
        self._next: dict[int, int] = dict(self.starts)  # each vehicle's next target, when not the tour's successor
        self._respace = False

    def _tour(self, problem: Problem) -> None:
        """One good closed tour of ``problem``'s targets and each one's phase on it."""
        self.problem = problem
        self.tour = good_tour(problem.leg_m)
        self.length_m = tour_length(problem.leg_m, self.tour)
        n = len(self.tour)
        self._succ = {k: self.tour[(i + 1) % n] for i, k in enumerate(self.tour)}
        # phase[i]: steps from the tour's first observation to the observation of tour[i]
        self.phase: list[int] = [0]
        for a, b in zip(self.tour, self.tour[1:]):
            self.phase.append(self.phase[-1] + problem.leg_steps[a][b] + problem.t_obs)
        self.cycle_steps = self.phase[-1] + (problem.leg_steps[self.tour[-1]][self.tour[0]] + problem.t_obs if n > 1
                                             else problem.t_obs)

    def reconfigure(self, problem: Problem, *, vehicles: frozenset[int], now: int) -> None:
        """The operator's repair: a new tour with global knowledge, the survivors re-spaced at the next decision."""
        self._tour(problem)
        self._next = {}
        self._respace = True

    def _approach(self, now: int, sit: VehicleSituation) -> list[int]:
        """Steps from ``now`` until this vehicle could complete an observation of each tour target.

        A committed vehicle finishes its visit first (observing that target
        again costs nothing more); a free one leaves from where it is.
        """
        pb, c = self.problem, sit.committed
        if c is not None:
            wait = max(0, c.done - now)
            return [wait + (0 if k == c.target else pb.leg_steps[c.target][k] + pb.t_obs) for k in self.tour]
        steps = _steps_to(pb, sit)
        return [steps[k] + pb.t_obs for k in self.tour]

    def _spread(self, approach: Mapping[int, list[int]]) -> dict[int, int]:
        """Each vehicle's starting target, so that the fleet's phases on the cycle are evenly spaced.

        ``approach[vid][i]``: steps until the vehicle could complete its first
        observation of ``tour[i]`` (from home at start-up, from where it is
        after a repair). A vehicle that starts with ``tour[i]`` sits, now, at the virtual
        phase ``phase[i] − approach`` of the cycle. Candidates put the first
        vehicle exactly on its slot (every starting target in turn) and the
        others as close to theirs as they can. The steady-state mean idleness
        of a candidate is ``sum(gap²) / (2 × cycle)``; among the candidates
        within half a step of the best one, the earliest first visit of every
        target wins (the transient matters too over a finite horizon).
        """
        vids, n_targets, cycle = sorted(approach), len(self.tour), self.cycle_steps
        offsets = {vid: [(self.phase[i] - approach[vid][i]) % cycle for i in range(n_targets)] for vid in vids}
        gap = cycle / len(vids)
        # from one common place every slot order is the same; otherwise try them all (small fleets)
        same_home = len({tuple(approach[v]) for v in vids}) == 1
        orders = [tuple(range(len(vids)))] if same_home or len(vids) > 6 else list(permutations(range(len(vids))))
        candidates: list[tuple[float, int, dict[int, int]]] = []
        for anchor in range(n_targets):
            base = offsets[vids[0]][anchor]
            for slots in orders:
                taken: set[int] = set()
                choice: dict[int, int] = {}
                for vid, slot in zip(vids, slots):
                    want = (base + (slot - slots[0]) * gap) % cycle
                    free = [i for i in range(n_targets) if i not in taken] or list(range(n_targets))
                    choice[vid] = min(free, key=lambda i: (_circular(offsets[vid][i], want, cycle), i))
                    taken.add(choice[vid])
                phases = sorted(offsets[vid][i] for vid, i in choice.items())
                gaps = [b - a for a, b in zip(phases, [*phases[1:], phases[0] + cycle])]
                first_visit = max(min(approach[vid][i] + (self.phase[j] - self.phase[i]) % cycle
                                      for vid, i in choice.items()) for j in range(n_targets))
                candidates.append((sum(g * g for g in gaps) / (2 * cycle), first_visit, choice))
        steady = min(c[0] for c in candidates)
        best = min((c for c in candidates if c[0] <= steady + 0.5), key=lambda c: (c[1], c[0]))
        return {vid: self.tour[i] for vid, i in best[2].items()}

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]:
        """Keep committed vehicles on course; send each free one to the next target of its cycle.

        After a repair every vehicle gets its new starting target (the
        committed ones once their visit is done).
        """
        self.stats.epochs += 1
        if self._respace:
            self._respace = False
            self._next = self._spread({vid: self._approach(now, sit) for vid, sit in situations.items()})
        pb = self.problem
        out: dict[int, Itinerary] = {}
        for vid, sit in situations.items():
            c = sit.committed
            if c is not None and vid in self._next:  # finish the visit, then join the new loop
                if self._next[vid] == c.target:
                    self._next[vid] = self._succ[c.target]
                ks = self._chain(self._next[vid])  # popped when the vehicle is free again
                tail = _timed(pb, vid, c.done, pb.leg_steps[c.target][ks[0]], ks).visits
                out[vid] = Itinerary(vehicle=vid, visits=(c, *tail), committed=True)
                continue
            if c is not None and vid in previous:
                out[vid] = previous[vid]
                continue
            steps = _steps_to(pb, sit)
            if vid in self._next:
                first = self._next.pop(vid)
            elif sit.at_target is not None:
                first = self._succ[sit.at_target]
            else:  # nowhere on the loop (cannot happen after a repair): join it at the nearest target
                first = min(self.tour, key=lambda k: (steps[k], k))
            ks = self._chain(first)
            out[vid] = _timed(pb, vid, now, steps[first], ks)
        return out

    def _chain(self, first: int) -> list[int]:
        """``first`` and its successors on the tour, ``lookahead`` targets in all."""
        ks = [first]
        while len(ks) < self.lookahead:
            ks.append(self._succ[ks[-1]])
        return ks


def _circular(a: float, b: float, period: float) -> float:
    d = abs(a - b) % period
    return min(d, period - d)


class GreedyStrategy:
    """Each free vehicle takes the free target with the most idleness gained per step it costs."""

    name = "greedy"

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.stats = NegotiationStats()

    def reconfigure(self, problem: Problem, *, vehicles: frozenset[int], now: int) -> None:
        """Pick from the new problem's targets; the heuristic has no other state."""
        self.problem = problem

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]:
        """Free vehicles in id order pick a target nobody holds; committed ones keep theirs."""
        self.stats.epochs += 1
        pb = self.problem
        out: dict[int, Itinerary] = {}
        taken = {s.committed.target for s in situations.values() if s.committed is not None}
        for vid in sorted(situations):
            sit = situations[vid]
            if sit.committed is not None and vid in previous:
                out[vid] = previous[vid]
                continue
            steps = _steps_to(pb, sit)
            best, best_score = None, -1.0
            for k in range(pb.n):
                if k in taken or k == sit.at_target:
                    continue
                travel = steps[k]
                score = (now - last_obs[k] + travel) / (travel + pb.t_obs)
                if score > best_score + _EPS:
                    best, best_score = k, score
            if best is None:  # every other target is held: stay free this epoch
                out[vid] = Itinerary(vehicle=vid)
                continue
            taken.add(best)
            out[vid] = _timed(pb, vid, now, steps[best], [best])
        return out
