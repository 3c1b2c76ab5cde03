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
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

from agentd.errors import PlanningError
from agentd.model.mission import Rank
from agentd.model.problem import Problem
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


class _Node:
    __slots__ = ("score", "utility", "exposure", "metres", "time", "at", "fuel", "mask", "visits")

    def __init__(self, score: float, utility: float, exposure: float, metres: float, time: int,
                 at: int, fuel: float, mask: int, visits: tuple[Visit, ...]) -> None:
        self.score = score
        self.utility = utility
        self.exposure = exposure
        self.metres = metres
        self.time = time
        self.at = at
        self.fuel = fuel
        self.mask = mask
        self.visits = visits


def plan(problem: Problem, request: PlanRequest, *, stop: Callable[[], bool] | None = None) -> Iterator[Itinerary]:
    """Yield ever better itineraries for ``request`` (anytime; stop whenever).

    ``stop`` is asked before every expansion; when it answers True the search
    ends (the daemon's cut at the Planning budget, from another thread).
    """
    sit = request.situation
    vid = sit.vehicle
    window_end = request.now + problem.t_w
    fuel_model = problem.fuel
    burn = fuel_model.burn_per_m
    home_m = problem.home_m.get(vid)
    if home_m is None:
        raise PlanningError(f"vehicle {vid} has no home in the mission")
    prefix: tuple[Visit, ...] = ()
    fuel = sit.fuel
    if sit.committed is not None:
        c = sit.committed
        prefix = (c,)
        start_time, at = c.done, c.target
        if sit.at_target != c.target:
            fuel -= burn * problem.geometry.distance(sit.position, problem.positions[c.target])
    else:
        start_time, at = request.now, (sit.at_target if sit.at_target is not None else -1)
    if at >= 0:
        first_m, first_steps, first_x = problem.leg_m[at], problem.leg_steps[at], problem.leg_exposure[at]
    else:
        first_m, first_steps, first_x = problem.legs_from(sit.position)
    candidates = sorted(k for k in request.candidates if k != at and k not in {v.target for v in prefix})
    last_obs = request.last_obs
    t_obs = problem.t_obs
    gain = problem.utility.gain
    f_min = fuel_model.f_min
    fuel_on = fuel_model.enabled

    by_rate = problem.rank is Rank.RATE

    def itinerary(node: _Node) -> Itinerary:
        return Itinerary(vehicle=vid, visits=prefix + node.visits, committed=bool(prefix),
                         utility=node.utility, exposure=node.exposure, flight_m=node.metres,
                         span=node.time - start_time)

    root = _Node(0.0, 0.0, 0.0, 0.0, start_time, at, fuel, 0, ())
    best_merit = 0.0
    yield itinerary(root)
    counter = 0
    heap: list[tuple[float, int, _Node]] = [(0.0, 0, root)]
    expansions = 0
    while heap and expansions < request.max_expansions:
        if stop is not None and stop():
            return
        _, _, node = heapq.heappop(heap)
        expansions += 1
        if node.at >= 0:
            row_m, row_steps, row_x = problem.leg_m[node.at], problem.leg_steps[node.at], problem.leg_exposure[node.at]
        else:
            row_m, row_steps, row_x = first_m, first_steps, first_x
        for k in candidates:
            bit = 1 << k
            if node.mask & bit:
                continue
            arrive = node.time + row_steps[k]
            done = arrive + t_obs
            if done > window_end:
                continue
            metres = row_m[k]
            fuel_left = node.fuel - burn * metres
            if fuel_on and fuel_left - burn * home_m[k] < f_min:
                continue
            g = gain(k, last_obs[k], done, window_end)
            x = row_x[k]
            utility = node.utility + g
            exposure = node.exposure + x
            score = utility - exposure
            child = _Node(score, utility, exposure, node.metres + metres, done, k, fuel_left,
                          node.mask | bit, node.visits + (Visit(target=k, arrive=arrive, done=done),))
            rate = score / (done - start_time + 1)
            merit = rate if by_rate else score
            if merit > best_merit:
                best_merit = merit
                yield itinerary(child)
            counter += 1
            heapq.heappush(heap, (-rate, counter, child))


def best_plan(problem: Problem, request: PlanRequest) -> Itinerary:
    """Run the anytime planner to its expansion bound and return the best itinerary."""
    result: Itinerary | None = None
    for result in plan(problem, request):
        pass
    assert result is not None  # plan() always yields the empty itinerary first
    return result


def library(problem: Problem, request: PlanRequest, size: int = 8) -> list[Itinerary]:
    """The last ``size`` improving candidates (best last): the itinerary library of section 3.4."""
    found = list(plan(problem, request))
    return found[-size:]
