"""The daemon's off-loop planner: cut at its deadline with the partial library, loop never blocked."""

from __future__ import annotations

import asyncio
import time

from agentd.daemon.library import run_planner
from agentd.model.problem import FreeSpace, Problem
from agentd.planning.itinerary import VehicleSituation
from agentd.planning.micro import PlanRequest
from sitl.batch.scenarios import paper_mission


def request(problem: Problem) -> PlanRequest:
    return PlanRequest(now=0, situation=VehicleSituation(vehicle=1, position=(20.0, 20.0), fuel=100.0),
                       candidates=frozenset(range(problem.n)), last_obs=[0] * problem.n, max_expansions=500)


def test_slow_planner_is_cut_on_time_and_keeps_partial_itineraries() -> None:
    problem = Problem(paper_mission(2), FreeSpace())
    beats: list[float] = []

    async def main():
        loop = asyncio.get_running_loop()

        async def heartbeat() -> None:
            while True:
                beats.append(time.monotonic())
                await asyncio.sleep(0.005)

        hb = asyncio.create_task(heartbeat())
        started = loop.time()
        run = await run_planner(problem, request(problem), started + 0.1, slowdown_s=0.01)
        hb.cancel()
        return run, loop.time() - started

    run, elapsed = asyncio.run(main())
    assert run.cut and 0.1 <= elapsed < 0.15
    assert len(run.candidates) >= 2 and run.candidates[-1].visits, "partial itineraries are kept"
    scores = [c.score for c in run.candidates]
    assert scores == sorted(scores)
    assert max(b - a for a, b in zip(beats, beats[1:])) < 0.03


def test_fast_planner_finishes_uncut() -> None:
    problem = Problem(paper_mission(2), FreeSpace())

    async def main():
        loop = asyncio.get_running_loop()
        return await run_planner(problem, request(problem), loop.time() + 5.0)

    run = asyncio.run(main())
    assert not run.cut and run.candidates
