"""The intention scheduler: every reaction is a walk through the verified routing table.

Theory of operation. A stimulus (an event from belief revision) starts a
*reaction*. The scheduler hands the token to the intention the network's
routing table names (``IntentionNetwork.route``, the same table SPIN checks),
runs it under ``asyncio.timeout_at`` at its declared budget, and follows the
outcome it returns to the next intention, until the table says the reaction is
complete. An intention that reaches its budget is cut: it is asked for its
partial result (``Intention.cut``), the cut is counted, and the walk goes on.
Measured durations and the reaction time feed the ``TimingMonitor``; a reaction
slower than the deadline is counted and logged as a miss. Reactions run one at
a time (the model's single token): a new stimulus waits for the running one.

Each run is measured in wall time, and the loop thread's scheduler statistics
are sampled around it (``agentd.timing.schedstat``: CPU time and time spent
runnable on the host's run queue). The monitor gets both: a run over its budget
only by the time the host did not run us is pre-emption, not an overrun.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

from agentd.daemon.perceptions import Event
from agentd.timing import COMPLETED, TimingMonitor
from agentd.timing.network import Guard, IntentionNetwork
from agentd.timing.schedstat import THREAD, Sample

log = logging.getLogger("agentd.scheduler")


@dataclass
class Reaction:
    """One stimulus and what the intentions hand each other while reacting to it."""

    event: Event
    started: float  # loop time the stimulus arrived
    data: dict[str, Any] = field(default_factory=dict)
    path: list[tuple[str, str]] = field(default_factory=list)  # (intention, outcome) in order


class Intention(Protocol):
    """One intention: runs within ``deadline`` (loop time) and names its outcome."""

    name: str

    async def run(self, reaction: Reaction, deadline: float) -> str: ...

    def cut(self, reaction: Reaction) -> str:
        """The outcome when the budget ran out (keep what was found so far)."""
        ...


class Scheduler:
    """Runs reactions through the routing table under declared budgets."""

    def __init__(self, network: IntentionNetwork, intentions: dict[str, Intention], monitor: TimingMonitor,
                 *, time: Callable[[], float] | None = None, cpu: Callable[[], Sample] = THREAD.sample) -> None:
        missing = [n for n in network.names if n not in intentions]
        if missing:
            raise ValueError(f"no implementation for intentions {missing}")
        self.network = network
        self.intentions = intentions
        self.monitor = monitor
        self._time = time
        self._cpu = cpu  # the calling (loop) thread's cumulative CPU and run-queue time
        self._lock = asyncio.Lock()
        self.counters = {"reactions": 0, "cuts": 0, "deadline_misses": 0, "intention_failures": 0}
        self.active: str = "idle"

    def now(self) -> float:
        return self._time() if self._time is not None else asyncio.get_running_loop().time()

    async def react(self, event: Event, *, arrived: float | None = None, entry: str | None = None,
                    data: dict[str, Any] | None = None) -> Reaction:
        """React to ``event``, timed from ``arrived`` (the perception's arrival; default now)."""
        arrived = self.now() if arrived is None else arrived
        reaction = Reaction(event=event, started=arrived, data=dict(data or {}))
        async with self._lock:
            await self._walk(reaction, entry)
        elapsed = self.now() - arrived
        self.counters["reactions"] += 1
        if not self.monitor.record_reaction(elapsed):
            self.counters["deadline_misses"] += 1
            log.warning("reaction.deadline_missed event=%s elapsed_s=%.3f path=%s", event.kind.value, elapsed,
                        reaction.path)
        return reaction

    async def _walk(self, reaction: Reaction, entry: str | None) -> None:
        net = self.network
        name = entry or net.target("stimulus")
        replans = 0
        while True:
            intention = self.intentions[name]
            started = self.now()
            before = self._cpu()  # inside the wall-time window: a wait is never counted that the run did not have
            deadline = started + net.budget_s(name)
            self.active = name
            try:
                async with asyncio.timeout_at(self._loop_time(deadline)):
                    outcome = await intention.run(reaction, deadline)
            except TimeoutError:
                self.counters["cuts"] += 1
                outcome = intention.cut(reaction)
                log.info("intention.cut intention=%s budget_s=%.3f", name, net.budget_s(name))
            except Exception:  # noqa: BLE001 - our bug: keep the agent alive, count it, show it
                self.counters["intention_failures"] += 1
                log.exception("intention.failed intention=%s event=%s", name, reaction.event.kind.value)
                outcome = intention.cut(reaction)
            finally:
                self.active = "idle"
            after = self._cpu()
            elapsed = self.now() - started
            known = before.known and after.known
            self.monitor.record(name, elapsed, waited_s=max(0.0, after.wait_s - before.wait_s) if known else None,
                                cpu_s=max(0.0, after.cpu_s - before.cpu_s))
            reaction.path.append((name, outcome))
            handoff = net.route(name, outcome, replans_used=replans)
            if handoff.guard is Guard.REPLAN_LEFT:
                replans += 1
            if handoff.channel == COMPLETED:
                return
            name = net.target(handoff.channel)

    def _loop_time(self, t: float) -> float:
        if self._time is None:
            return t
        loop = asyncio.get_running_loop()
        return loop.time() + (t - self._time())
