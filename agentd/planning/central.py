"""The centralized best-first planner: the paper's efficiency baseline (section 5.3).

One deliberator sees the whole fleet's state at every decision epoch and plans
every vehicle with the *same* micro-level planner the vehicles use. Starting
from the commitment-filtered previous plans, it sweeps the vehicles in order of
availability (earliest free first, then id), replanning each against the
current plans of all the others (Gauss-Seidel best response on the potential
function of eq. 10), for ``passes`` sweeps; remaining overlaps are resolved by
the earliest-arrival rule, and free vehicles commit to their first visit. No
randomness and no messages: it is what DSA would do with perfect, sequential
information.
"""

from __future__ import annotations

from typing import Mapping, Sequence

from agentd.model.problem import Problem
from agentd.planning.conflicts import check_strategic_collisions, commitment_filter, resolve
from agentd.planning.itinerary import Itinerary, VehicleSituation
from agentd.planning.micro import PlanRequest, best_plan


def plan_fleet(
    problem: Problem,
    now: int,
    situations: Mapping[int, VehicleSituation],
    previous: Mapping[int, Itinerary],
    last_obs: Sequence[int],
    *,
    passes: int = 2,
    max_expansions: int = 48,
) -> dict[int, Itinerary]:
    """Plan every vehicle centrally for the epoch at step ``now``."""
    plans = {
        vid: commitment_filter(problem, sit, now, previous.get(vid), last_obs) for vid, sit in situations.items()
    }

    def available(vid: int) -> tuple[int, int]:
        c = situations[vid].committed
        return (c.done if c is not None else now, vid)

    order = sorted(situations, key=available)
    everything = problem.all_targets
    # The planner is pure and a vehicle's request differs between passes only by its candidates:
    # when they come back the same (the sweep has settled for it), so does the plan.
    memo: dict[tuple[int, frozenset[int]], Itinerary] = {}
    for _ in range(passes):
        for vid in order:
            others = [plans[u] for u in order if u != vid]
            _, conflict_free, _ = check_strategic_collisions(plans[vid], others, everything)
            planned = memo.get((vid, conflict_free))
            if planned is None:
                request = PlanRequest(now=now, situation=situations[vid], candidates=conflict_free,
                                      last_obs=last_obs, max_expansions=max_expansions)
                planned = memo[(vid, conflict_free)] = best_plan(problem, request)
            plans[vid] = planned
    final: dict[int, Itinerary] = {}
    for vid in order:
        mine = resolve(plans[vid], {u: plans[u] for u in order if u != vid})
        if mine.visits and not mine.committed:
            mine = Itinerary(vehicle=vid, visits=mine.visits, committed=True, utility=mine.utility,
                             exposure=mine.exposure, flight_m=mine.flight_m)
        final[vid] = mine
    return final
