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
candidates); a node is a plain tuple, built when it is queued; its gain is
``UtilityModel.gain``'s cached sums evaluated inline
(``UtilityModel.window_sums``); ``best_plan`` builds only the last
``Itinerary``. The children, their numbering and every float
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
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit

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


# A search node is a plain tuple, the cheapest thing Python builds: on the paper's mission most
# queued children are expanded, and a slotted class's __init__ per node was ~9% of a batch run:
# (utility, exposure, metres, time, at, fuel, mask, arrive, parent), where ``time`` is when the
# last visit's observation completes (or the start), ``at`` the last visit's target (or where
# the search starts, -1 for a free position), ``mask`` has bit k set for each target among the
# visits, and ``parent`` is the node it extends (None for the root, whose fields are no visit).
_Node = tuple


def _visits(node: _Node) -> tuple[Visit, ...]:
    """The visits from the root to ``node``, in order (its parent chain)."""
    chain: list[Visit] = []
    while node[8] is not None:
        chain.append(Visit(target=node[4], arrive=node[7], done=node[3]))
        node = node[8]
    return tuple(reversed(chain))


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
            if sit.at_target != c.target:
                self.fuel -= burn * problem.geometry.distance(sit.position, problem.positions[c.target])
        else:
            self.start_time, self.at = request.now, (sit.at_target if sit.at_target is not None else -1)
        at = self.at
        if at >= 0:  # the row the root is expanded from: Problem.rows' layout
            self.first = problem.rows[at]
        else:
            metres, steps, exposure = problem.legs_from(sit.position)
            order, order_steps = reach_order(steps)
            self.first = (metres, steps, exposure, order_steps, prefix_masks(order))
        # the committed visit's target is ``at`` itself, so that is the only one to leave out
        candidates = sorted(frozenset(request.candidates).difference((at,) if at >= 0 else ()))
        if candidates and not 0 <= candidates[0] <= candidates[-1] < problem.n:
            bad = [k for k in candidates if not 0 <= k < problem.n]
            raise PlanningError(f"candidate targets {bad} are not targets of the problem (0..{problem.n - 1})")
        self.candidates = candidates

    def itinerary(self, node: _Node) -> Itinerary:
        utility, exposure, metres, time = node[:4]
        return Itinerary(vehicle=self.vid, visits=self.prefix + _visits(node), committed=bool(self.prefix),
                         utility=utility, exposure=exposure, flight_m=metres, span=time - self.start_time)

    def improving(self, stop: Callable[[], bool] | None) -> Iterator[_Node]:
        """The root, then every node whose merit beats the best so far, in the order they are found.

        The queue holds ``(-rate, counter, child)``.
        """
        problem, request = self.problem, self.request
        window_end = request.now + problem.t_w
        burn, f_min, fuel_on = problem.fuel.burn_per_m, problem.fuel.f_min, problem.fuel.enabled
        home_m, start_time = self.home_m, self.start_time
        rows, first = problem.rows, self.first
        max_expansions = request.max_expansions
        last_obs = request.last_obs
        t_obs = problem.t_obs
        latest = window_end - t_obs  # the latest a visit's observation may start
        gain, window_sums = problem.utility.gain, problem.utility.window_sums
        sums: list[tuple[list[float], float] | None] = [None] * problem.n
        allowed = 0  # bit k: target k may be taken
        for k in self.candidates:
            sums[k] = window_sums(k, last_obs[k], window_end)
            allowed |= 1 << k
        push, pop = heapq.heappush, heapq.heappop
        by_rate = problem.rank is Rank.RATE

        node: _Node = (0.0, 0.0, 0.0, start_time, self.at, self.fuel, 0, start_time, None)
        best_merit = 0.0
        yield node
        counter = 0
        heap: list[tuple[float, int, _Node]] = []
        expansions = 0
        while True:  # node: the root first, then the best of the queue
            if stop is not None and stop():
                return
            expansions += 1
            utility0, exposure0, metres0, time, at, fuel, mask, _, _ = node
            row_m, row_steps, row_x, order_steps, order_masks = rows[at] if at >= 0 else first
            # A child must complete inside the window: steps <= latest - time (time + steps +
            # t_obs <= window_end). The targets within reach are a prefix of the row ordered by leg time,
            # found by bisection and named by one bit set; less the visited ones and those not
            # allowed, its bits are the children, taken lowest first: in index order, the order
            # the children are numbered in.
            bits = order_masks[bisect_right(order_steps, latest - time)] & allowed & ~mask
            while bits:
                low = bits & -bits
                bits ^= low
                k = low.bit_length() - 1
                steps = row_steps[k]
                done = time + steps + t_obs
                if fuel_on:
                    fuel_left = fuel - burn * row_m[k]
                    if fuel_left - burn * home_m[k] < f_min:
                        continue
                else:  # no fuel model: the fuel is never read, carry it as it is
                    fuel_left = fuel
                lk = last_obs[k]
                ws = sums[k]
                if ws is not None and done > lk:  # gain's cached sums, inline (UtilityModel.window_sums)
                    pre, pre_b = ws
                    g = pre[window_end - done] - (pre_b - pre[done - lk - 1])
                else:
                    g = gain(k, lk, done, window_end)
                utility = utility0 + g
                exposure = exposure0 + row_x[k]
                score = utility - exposure
                rate = score / (done - start_time + 1)
                child = (utility, exposure, metres0 + row_m[k], done, k, fuel_left, mask | low, time + steps, node)
                if (rate if by_rate else score) > best_merit:
                    best_merit = rate if by_rate else score
                    yield child
                counter += 1
                push(heap, (-rate, counter, child))
            if not heap or expansions >= max_expansions:
                return
            node = pop(heap)[2]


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
