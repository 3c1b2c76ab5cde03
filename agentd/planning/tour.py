"""Closed tours over a cost matrix, solved by PyVRP (a maintained HGS solver), deterministically.

The patrol planner (``agentd.planning.patrol``) needs good closed tours of a
few to a few hundred targets, and every vehicle of the fleet must find the
*same* tour from the same mission, so the solver runs for a fixed number of
iterations with a fixed seed, never against a wall-clock limit. Tiny
instances (three targets or fewer) need no solver.
"""

from __future__ import annotations

from typing import Sequence

from agentd.errors import PlanningError

# Iterations of PyVRP's genetic search: enough to reach the optimum on the paper's
# 20-target instances (checked against an exact solver), about 0.7 s for 200 targets.
ITERATIONS_SMALL = 300
ITERATIONS_TINY = 100  # up to 12 nodes
ITERATIONS_LARGE = 500
SEED = 1


def solve_tour(cost: Sequence[Sequence[int]], *, iterations: int | None = None, seed: int = SEED) -> list[int]:
    """A short closed tour visiting every node of the square integer ``cost`` matrix once, starting at node 0."""
    n = len(cost)
    if any(len(row) != n for row in cost):
        raise PlanningError(f"tour cost matrix must be square, got {n} rows of lengths {sorted({len(r) for r in cost})}")
    if n <= 3:
        return list(range(n))
    from pyvrp import Model  # imported on first use: a few MB the daemon needs only when it plans a patrol
    from pyvrp.stop import MaxIterations

    model = Model()
    locations = [model.add_location(0.0, 0.0) for _ in range(n)]
    depot = model.add_depot(locations[0])
    model.add_vehicle_type(num_available=1, start_depot=depot, end_depot=depot)
    for loc in locations[1:]:
        model.add_client(loc)
    for i, a in enumerate(locations):
        row = cost[i]
        for j, b in enumerate(locations):
            if i != j:
                model.add_edge(a, b, distance=int(row[j]))
    its = iterations if iterations is not None else (
        ITERATIONS_TINY if n <= 12 else ITERATIONS_SMALL if n <= 60 else ITERATIONS_LARGE)
    result = model.solve(stop=MaxIterations(its), seed=seed, collect_stats=False, display=False)
    routes = result.best.routes()
    if len(routes) != 1:
        raise PlanningError(f"tour solver returned {len(routes)} routes for one vehicle")
    tour = [0] + [a.idx + 1 for a in routes[0].schedule() if a.is_client()]  # client idx counts clients only
    if sorted(tour) != list(range(n)):
        raise PlanningError("tour solver returned a route that does not visit every node once")
    return tour


def tour_cost(cost: Sequence[Sequence[float]], tour: Sequence[int]) -> float:
    """Cost of the closed tour ``tour`` under ``cost``."""
    if len(tour) < 2:
        return 0.0
    return sum(cost[a][b] for a, b in zip(tour, [*tour[1:], tour[0]]))
