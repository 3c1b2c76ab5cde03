"""Micro-level (single-UAV) planning: anytime best-first search over the window.

Theory of operation. A node is a partial itinerary: the targets visited so far
(in order), where and when the vehicle is free, and its fuel. Expanding a node
appends one more conflict-free target whose observation completes inside the
window ``[now, now + t_w]`` and that leaves enough fuel to get home above
``f_min``. A node's score is the agent's marginal window utility (eq. 11-12,
``UtilityModel.gain``) less the threat penalty of its legs. Nodes leave a
priority queue best score-rate first (score per step of time used, so long
and short itineraries compete fairly); every node whose *merit* beats the best
so far is *yielded*, so the caller can stop the generator at any moment and
keep the best itinerary found. The merit is the mission's ``planner.rank``:
the score itself (``total``, the paper's) or the score-rate (``rate``), see
``Itinerary.merit``. ``max_expansions`` bounds the work
deterministically; the daemon also cuts it at its deadline.

Speed (the search is the cost of a batch run and of the daemon's Planning
step): a node looks only at the targets it can still reach inside the window,
a prefix of its row ordered by leg time (``Problem.reach_order``) found by
bisection and held as one bit set (``Problem.reach_masks``), so its children
are the bits left after two ``&`` with the candidates and its visits (on the
paper's mission a node has about one and a half children among some fifteen
candidates); a node is a plain tuple, built when it is queued, and is its own queue
entry; its gain is one item of the target's gain row for the window
(``UtilityModel.gain_row``: ``gain``'s floats, remembered per gap in the
process's shared ``GapTable``); the metres and arrivals are added up only for
the ``Itinerary`` that is returned, and ``best_plan`` builds only the last
one. The children, their numbering and every float
are those of the plain search (tests/test_planner.py keeps one to compare).
"""

from __future__ import annotations

import heapq
from bisect import bisect_right
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

from agentd.errors import PlanningError
from agentd.model.mission import Rank
from agentd.model.problem import Problem, prefix_masks, reach_order
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit, visit

@dataclass(frozen=True, kw_only=True)
class PlanRequest:
    """One planning call: a vehicle, the epoch, the targets it may take, the idleness picture."""

    now: int
    situation: VehicleSituation
    candidates: frozenset[int]
    last_obs: Sequence[int]
    max_expansions: int = 48

    def __post_init__(self) -> None:
        if self.max_expansions < 1:
            raise PlanningError(f"max_expansions must be >= 1, got {self.max_expansions}")


# A search node is a plain tuple, the cheapest thing Python builds, and it is its own queue
# entry: (-rate, counter, utility, exposure, time, at, fuel, mask, parent). The queue orders by
# the first two (``counter`` numbers the children in the order they are made, so it breaks ties
# and the comparison never reaches the rest). ``time`` is when the last visit's observation
# completes (or the start), ``at`` the last visit's target (or where the search starts, -1 for a
# free position, whose row is then ``rows[-1]``), ``mask`` has bit k set for each target among
# the visits, and ``parent`` is the node it extends (None for the root, whose fields are no
# visit). A visit's arrival (``time - t_obs``) and the metres flown are not carried:
# ``_Search.itinerary`` adds the legs up along the chain in flight order, the float a running
# sum gives.
_Node = tuple


class _Gains(dict):
    """A target's gains in one window by ``window_end - done``, each asked of ``gain`` once.

    For a target with no gain row (``UtilityModel.gain_row`` is None: a piecewise rate), so
    the search reads every target's gain as ``gains[k][window_end - done]``.
    """

    def __init__(self, gain: Callable[[int, int, int, int], float], k: int, last: int, window_end: int) -> None:
        super().__init__()
        self.args = (gain, k, last, window_end)

    def __missing__(self, j: int) -> float:
        gain, k, last, window_end = self.args
        g = self[j] = gain(k, last, window_end - j, window_end)
        return g


class _Search:
    """One planning call's set-up and its best-first search (``plan`` and ``best_plan`` share it)."""

    def __init__(self, problem: Problem, request: PlanRequest) -> None:
        sit = request.situation
        self.problem, self.request, self.vid = problem, request, sit.vehicle
        self.home_m = problem.home_m.get(self.vid)
        if self.home_m is None:
            raise PlanningError(f"vehicle {self.vid} has no home in the mission")
        burn = problem.fuel.burn_per_m
        self.prefix: tuple[Visit, ...] = ()
        self.fuel = sit.fuel
        if sit.committed is not None:
            c = sit.committed
            self.prefix = (c,)
            self.start_time, self.at = c.done, c.target
            if sit.at_target != c.target and burn:
                self.fuel -= burn * problem.geometry.distance(sit.position, problem.positions[c.target])
        else:
            self.start_time, self.at = request.now, (sit.at_target if sit.at_target is not None else -1)
        at = self.at
        if at >= 0:  # the rows the search reads: Problem.rows' layout
            self.rows = problem.rows
        else:  # from a free position: its row is read as rows[-1] (the root's ``at``)
            metres, steps, exposure = problem.legs_from(sit.position)
            order, order_steps = reach_order(steps)
            self.rows = problem.rows + [(metres, steps, exposure, order_steps, prefix_masks(order))]
        # the committed visit's target is ``at`` itself, so that is the only one to leave out
        candidates = sorted(frozenset(request.candidates).difference((at,) if at >= 0 else ()))
        if candidates and not 0 <= candidates[0] <= candidates[-1] < problem.n:
            bad = [k for k in candidates if not 0 <= k < problem.n]
            raise PlanningError(f"candidate targets {bad} are not targets of the problem (0..{problem.n - 1})")
        self.candidates = candidates

    def itinerary(self, node: _Node) -> Itinerary:
        utility, exposure, time = node[2:5]
        chain: list[tuple[int, int]] = []  # (target, done) from the last visit back to the first
        while node[8] is not None:
            chain.append((node[5], node[4]))
            node = node[8]
        chain.reverse()
        rows, t_obs, at = self.rows, self.problem.t_obs, self.at
        visits = list(self.prefix)
        metres = 0.0
        for k, done in chain:  # the legs' metres in flight order, as the search's running sum would add them
            metres += rows[at][0][k]
            visits.append(visit(k, done - t_obs, done))
            at = k
        return Itinerary(vehicle=self.vid, visits=tuple(visits), committed=bool(self.prefix),
                         utility=utility, exposure=exposure, flight_m=metres, span=time - self.start_time)

    def improving(self, stop: Callable[[], bool] | None) -> Iterator[_Node]:
        """The root, then every node whose merit beats the best so far, in the order they are found.

        The queue holds the nodes themselves (``_Node``: ``-rate`` and ``counter`` first).
        """
        problem, request = self.problem, self.request
        window_end = request.now + problem.t_w
        burn, f_min, fuel_on = problem.fuel.burn_per_m, problem.fuel.f_min, problem.fuel.enabled
        home_m, start_time = self.home_m, self.start_time
        rows = self.rows
        max_expansions = request.max_expansions
        last_obs = request.last_obs
        t_obs = problem.t_obs
        latest = window_end - t_obs  # the latest a visit's observation may start
        before = start_time - 1  # a child's rate divides by done - before: the steps it spans
        gain, gain_row = problem.utility.gain, problem.utility.gain_row
        # window_end - done for any child: 0 .. t_w, or more when a late committed visit starts the search before now
        length = problem.t_w + 1 + max(0, request.now - start_time)
        # gains[k][window_end - done]: target k's gain when observed at ``done``, the float gain returns
        # (UtilityModel.gain_row; without a row, _Gains asks gain once per observation time)
        gains: list[list[float] | _Gains | None] = [None] * problem.n
        allowed = 0  # bit k: target k may be taken
        for k in self.candidates:
            row = gain_row(k, last_obs[k], window_end, length)
            gains[k] = row if row is not None else _Gains(gain, k, last_obs[k], window_end)
            allowed |= 1 << k
        push, pop = heapq.heappush, heapq.heappop
        by_rate = problem.rank is Rank.RATE

        node: _Node = (0.0, 0, 0.0, 0.0, start_time, self.at, self.fuel, 0, None)
        best_merit = 0.0
        yield node
        counter = 0
        heap: list[_Node] = []
        expansions = 0
        while True:  # node: the root first, then the best of the queue
            if stop is not None and stop():
                return
            expansions += 1
            _, _, utility0, exposure0, time, at, fuel, mask, _ = node
            row_m, row_steps, row_x, order_steps, order_masks = rows[at]
            bits = order_masks[bisect_right(order_steps, latest - time)] & allowed & ~mask
            time += t_obs
            while bits:
                low = bits & -bits
                bits ^= low
                k = low.bit_length() - 1
                done = time + row_steps[k]
                if fuel_on:
                    fuel_left = fuel - burn * row_m[k]
                    if fuel_left - burn * home_m[k] < f_min:
                        continue
                else:  # no fuel model: the fuel is never read, carry it as it is
                    fuel_left = fuel
                utility = utility0 + gains[k][window_end - done]
                exposure = exposure0 + row_x[k]
                score = utility - exposure
                rate = score / (done - before)
                counter += 1
                child = (-rate, counter, utility, exposure, done, k, fuel_left, mask | low, node)
                if (rate if by_rate else score) > best_merit:
                    best_merit = rate if by_rate else score
                    yield child
                push(heap, child)
            if not heap or expansions >= max_expansions:
                return
            node = pop(heap)


def plan(problem: Problem, request: PlanRequest, *, stop: Callable[[], bool] | None = None) -> Iterator[Itinerary]:
    """Yield ever better itineraries for ``request`` (anytime; stop whenever).

    ``stop`` is asked before every expansion; when it answers True the search
    ends (the daemon's cut at the Planning budget, from another thread).
    """
    search = _Search(problem, request)
    for node in search.improving(stop):
        yield search.itinerary(node)


def best_plan(problem: Problem, request: PlanRequest) -> Itinerary:
    """Run the anytime planner to its expansion bound and return the best itinerary.

    The same search as ``plan``, but only the last improvement is made an ``Itinerary``.
    """
    search = _Search(problem, request)
    best: _Node | None = None
    for best in search.improving(None):
        pass
    assert best is not None  # the search always yields the root (the empty itinerary) first
    return search.itinerary(best)


def library(problem: Problem, request: PlanRequest, size: int = 8) -> list[Itinerary]:
    """The last ``size`` improving candidates (best last): the itinerary library of section 3.4."""
    found = list(plan(problem, request))
    return found[-size:]
