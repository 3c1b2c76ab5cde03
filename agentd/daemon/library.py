"""The itinerary library of section 3.4, and the off-loop anytime planner that fills it."""

from __future__ import annotations

import asyncio
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from agentd.model.problem import Problem
from agentd.planning.itinerary import Itinerary
from agentd.planning.micro import PlanRequest, plan

_EXECUTOR = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")


@dataclass
class PlannerRun:
    """What one (possibly cut) planning call produced."""

    candidates: list[Itinerary] = field(default_factory=list)
    cut: bool = False
    seconds: float = 0.0


async def run_planner(problem: Problem, request: PlanRequest, deadline: float, *, slowdown_s: float = 0.0) -> PlannerRun:
    """Run the anytime planner in a worker thread until it ends or ``deadline`` (loop time) passes.

    The event loop stays free (heartbeats, Zenoh traffic); on the deadline the
    search is told to stop and the candidates found so far are returned at once.
    ``slowdown_s`` sleeps that long per expansion: a test hook that stands for a
    planner too slow for its budget.
    """
    loop = asyncio.get_running_loop()
    stop = threading.Event()
    out = PlannerRun()
    started = loop.time()

    def should_stop() -> bool:
        if slowdown_s:
            time.sleep(slowdown_s)
        return stop.is_set()

    def work() -> None:
        for candidate in plan(problem, request, stop=should_stop):
            if stop.is_set():
                return
            out.candidates.append(candidate)

    future = loop.run_in_executor(_EXECUTOR, work)
    try:
        async with asyncio.timeout_at(deadline):
            await asyncio.shield(future)
    except TimeoutError:
        stop.set()
        out.cut = True
    out.seconds = loop.time() - started
    out.candidates = list(out.candidates)
    return out


class Library:
    """The last planning call's candidates, best last; Safe-Path and Broker read it."""

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self.items: list[Itinerary] = []

    def fill(self, candidates: list[Itinerary]) -> None:
        self.items = candidates[-self.size:]

    def keep(self, predicate) -> None:  # type: ignore[no-untyped-def]
        self.items = [it for it in self.items if predicate(it)]
