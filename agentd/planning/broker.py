"""The Broker's choice (section 3.4): the library itinerary that best satisfies the active goal.

Pure: the daemon's Broker intention and the batch simulator call the same
function. Candidates come from the anytime planner (each improving on the last
by score). "Valid" means the itinerary still satisfies the constraints the
caller checks (``valid``), e.g. no crossing of a no-fly zone added after it was
planned. Goals (section 3.3):

- ``min_eci``: the highest merit: the score (window utility less threat
  penalty) or, under ``planner.rank: rate``, the score per step, the same
  ranking the planner used;
- ``min_time``: the shortest flight among candidates within 10% of the best utility;
- ``min_threat``: the least threat exposure among candidates within 10% of the best utility;
- ``weighted``: the best ``w_eci·U/U* − w_time·F/F* − w_threat·X/X*``, each
  term normalized by the library's largest value.
"""

from __future__ import annotations

from typing import Callable, Sequence

from agentd.model.mission import Goal, GoalConfig, Rank
from agentd.planning.itinerary import Itinerary

NEAR_BEST = 0.9


def choose(library: Sequence[Itinerary], goal: GoalConfig,
           valid: Callable[[Itinerary], bool] | None = None, rank: Rank = Rank.TOTAL) -> Itinerary | None:
    """The itinerary the goal prefers, or None when no candidate is valid."""
    pool = [it for it in library if valid is None or valid(it)]
    if not pool:
        return None
    if goal.kind is Goal.MIN_ECI:
        return max(pool, key=lambda it: (it.merit(rank), -it.flight_m))
    best_u = max(it.utility for it in pool)
    near = [it for it in pool if it.utility >= NEAR_BEST * best_u]
    if goal.kind is Goal.MIN_TIME:
        return min(near, key=lambda it: (it.flight_m, -it.utility))
    if goal.kind is Goal.MIN_THREAT:
        return min(near, key=lambda it: (it.exposure, -it.utility))
    u_max = best_u or 1.0
    f_max = max(it.flight_m for it in pool) or 1.0
    x_max = max(it.exposure for it in pool) or 1.0

    def weighted(it: Itinerary) -> float:
        return goal.w_eci * it.utility / u_max - goal.w_time * it.flight_m / f_max - goal.w_threat * it.exposure / x_max

    return max(pool, key=weighted)
