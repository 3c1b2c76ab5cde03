"""The intention scheduler: budgets cut on time, the routing table is followed, misses are counted."""

from __future__ import annotations

import asyncio
import os
import time

import pytest

from agentd.daemon.perceptions import Event, EventKind
from agentd.daemon.scheduler import Reaction, Scheduler
from agentd.timing import TimingMonitor, default_network
from agentd.timing.schedstat import PATH, Sample


class Scripted:
    """An intention that takes ``seconds`` and answers ``outcome`` (or ``cut_outcome`` when cut)."""

    def __init__(self, name: str, seconds: float, outcome: str, cut_outcome: str = "done") -> None:
        self.name, self.seconds, self.outcome, self.cut_outcome = name, seconds, outcome, cut_outcome
        self.runs = 0
        self.cuts = 0

    async def run(self, reaction: Reaction, deadline: float) -> str:
        self.runs += 1
        await asyncio.sleep(self.seconds)
        return self.outcome

    def cut(self, reaction: Reaction) -> str:
        self.cuts += 1
        return self.cut_outcome


def make(planning_s: float, broker_outcome: str = "valid", deadline: float = 0.5):
    net = default_network(deadline=deadline, br_time=0.02, safe_path=0.02, broker=0.02, planning=0.1, tick_s=0.01)
    intentions = {
        "Reactive": Scripted("Reactive", 0.0, "replan"),
        "SafePath": Scripted("SafePath", 0.0, "found"),
        "Planning": Scripted("Planning", planning_s, "done"),
        "Broker": Scripted("Broker", 0.0, broker_outcome),
    }
    monitor = TimingMonitor(net)
    return Scheduler(net, intentions, monitor), intentions, monitor


def event() -> Event:
    return Event(kind=EventKind.EPOCH, t=0.0)


def test_planning_past_its_budget_is_cut_on_time_and_the_reaction_goes_on() -> None:
    sched, intentions, monitor = make(planning_s=5.0)
    started = time.monotonic()
    reaction = asyncio.run(sched.react(event()))
    elapsed = time.monotonic() - started
    assert intentions["Planning"].cuts == 1 and sched.counters["cuts"] == 1
    assert 0.1 <= elapsed < 0.3, f"the cut at 0.1 s took {elapsed:.3f} s"
    assert reaction.path == [("Reactive", "replan"), ("Planning", "done"), ("Broker", "valid")]
    assert monitor.snapshot()["deadline_misses"] == 0


def test_broker_replans_at_most_once() -> None:
    sched, intentions, _ = make(planning_s=0.0, broker_outcome="invalid")
    reaction = asyncio.run(sched.react(event()))
    assert [name for name, _ in reaction.path] == ["Reactive", "Planning", "Broker", "Planning", "Broker"]
    assert intentions["Planning"].runs == 2


def test_a_reaction_over_the_deadline_is_counted_as_a_miss() -> None:
    # Every intention honours its budget, but the deadline is shorter than the path: a miss.
    sched, _, monitor = make(planning_s=5.0, broker_outcome="invalid", deadline=0.15)
    asyncio.run(sched.react(event()))
    assert sched.counters["deadline_misses"] == 1 and monitor.misses == 1


def test_the_loop_stays_responsive_while_planning_runs_to_its_cut() -> None:
    sched, _, _ = make(planning_s=5.0)
    beats: list[float] = []

    async def heartbeat() -> None:
        while True:
            beats.append(time.monotonic())
            await asyncio.sleep(0.01)

    async def main() -> None:
        hb = asyncio.create_task(heartbeat())
        await sched.react(event())
        hb.cancel()

    asyncio.run(main())
    gaps = [b - a for a, b in zip(beats, beats[1:])]
    assert len(beats) >= 8 and max(gaps) < 0.05


def test_missing_intention_implementation_is_refused() -> None:
    net = default_network(deadline=1.0, tick_s=0.01, br_time=0.01, safe_path=0.01, broker=0.01, planning=0.1)
    with pytest.raises(ValueError, match="no implementation"):
        Scheduler(net, {}, TimingMonitor(net))


class Broken(Scripted):
    async def run(self, reaction: Reaction, deadline: float) -> str:
        raise RuntimeError("a bug in an intention")


def test_a_failing_intention_is_counted_and_the_reaction_completes() -> None:
    sched, intentions, _ = make(planning_s=0.0)
    sched.intentions["Planning"] = Broken("Planning", 0.0, "done")
    reaction = asyncio.run(sched.react(event()))
    assert sched.counters["intention_failures"] == 1
    assert reaction.path[-1] == ("Broker", "valid")


def test_reaction_time_counts_from_the_perception_arrival() -> None:
    sched, _, monitor = make(planning_s=0.0)

    async def main() -> None:
        arrived = asyncio.get_running_loop().time() - 1.0  # it waited a second in the queue
        await sched.react(event(), arrived=arrived)

    asyncio.run(main())
    assert sched.counters["deadline_misses"] == 1 and monitor.misses == 1


class FakeSchedstat:
    """The loop thread's cumulative figures: each sample inside an intention run adds ``wait_per_run`` of waiting."""

    def __init__(self, wait_per_run: float, known: bool = True) -> None:
        self.wait_per_run, self.known = wait_per_run, known
        self.samples = 0

    def __call__(self) -> Sample:
        self.samples += 1
        runs_ended = self.samples // 2  # sampled before and after each run
        return Sample(cpu_s=0.001 * self.samples, wait_s=self.wait_per_run * runs_ended, known=self.known)


class Blocking(Scripted):
    """Holds the loop for ``seconds`` (compute, not an await): the budget's timeout cannot cut it."""

    async def run(self, reaction: Reaction, deadline: float) -> str:
        self.runs += 1
        time.sleep(self.seconds)
        return self.outcome


def make_with(cpu: FakeSchedstat, reactive_s: float):
    net = default_network(deadline=0.5, br_time=0.02, safe_path=0.02, broker=0.02, planning=0.1, tick_s=0.01)
    intentions = {"Reactive": Blocking("Reactive", reactive_s, "go_home"),  # Reactive only: one run per reaction
                  "SafePath": Scripted("SafePath", 0.0, "found"), "Planning": Scripted("Planning", 0.0, "done"),
                  "Broker": Scripted("Broker", 0.0, "valid")}
    monitor = TimingMonitor(net)
    return Scheduler(net, intentions, monitor, cpu=cpu), monitor


def test_the_scheduler_passes_the_run_queue_wait_and_a_preempted_run_is_not_a_violation() -> None:
    # Reactive takes 0.06 s of wall time over its 0.02 s budget; the host kept it off the CPU for 0.055 s of it
    cpu = FakeSchedstat(wait_per_run=0.055)
    sched, monitor = make_with(cpu, reactive_s=0.06)
    asyncio.run(sched.react(event()))
    assert cpu.samples == 2  # once before the run, once after
    snap = monitor.snapshot()
    assert snap["host_preempted"] == 1 and snap["violations"] == 0
    reactive = snap["intentions"]["Reactive"]
    assert reactive["wait"]["max_s"] == pytest.approx(0.055) and reactive["cpu"]["max_s"] == pytest.approx(0.001)


def test_an_overrun_the_wait_does_not_explain_stays_a_violation() -> None:
    sched, monitor = make_with(FakeSchedstat(wait_per_run=0.01), reactive_s=0.06)  # 0.05 s on our side
    asyncio.run(sched.react(event()))
    assert monitor.violations == 1 and monitor.host_preempted == 0


def test_without_schedstat_the_wait_is_unknown_and_wall_time_decides() -> None:
    sched, monitor = make_with(FakeSchedstat(wait_per_run=0.055, known=False), reactive_s=0.06)
    asyncio.run(sched.react(event()))
    assert monitor.violations == 1 and monitor.host_preempted == 0
    assert monitor.snapshot()["intentions"]["Reactive"]["wait_unknown"] == 1


@pytest.mark.skipif(not os.path.exists(PATH), reason="no /proc/thread-self/schedstat here")
def test_by_default_the_scheduler_samples_the_loop_threads_schedstat() -> None:
    sched, _, monitor = make(planning_s=0.0)
    asyncio.run(sched.react(event()))
    snap = monitor.snapshot()["intentions"]
    assert all(snap[n]["wait"]["count"] == 1 and snap[n]["wait_unknown"] == 0 for n in ("Reactive", "Planning", "Broker"))
    assert snap["Reactive"]["cpu"]["count"] == 1


def test_the_schedstat_window_lies_inside_the_wall_time_window() -> None:
    # pre-empted between a clock read and a sample, the wait would count time the run's wall time does not hold:
    # the samples come after the start and before the end, so the wait can only be short of the run, never over it
    calls: list[str] = []

    def clock() -> float:
        calls.append("clock")
        return time.monotonic()

    def cpu() -> Sample:
        calls.append("cpu")
        return Sample(cpu_s=0.0, wait_s=0.0, known=True)

    net = default_network(deadline=0.5, br_time=0.02, safe_path=0.02, broker=0.02, planning=0.1, tick_s=0.01)
    intentions = {"Reactive": Scripted("Reactive", 0.0, "go_home"), "SafePath": Scripted("SafePath", 0.0, "found"),
                  "Planning": Scripted("Planning", 0.0, "done"), "Broker": Scripted("Broker", 0.0, "valid")}
    sched = Scheduler(net, intentions, TimingMonitor(net), time=clock, cpu=cpu)

    async def main() -> None:
        await sched._walk(Reaction(event=event(), started=0.0), None)  # one run (Reactive -> completed)

    asyncio.run(main())
    samples = [i for i, c in enumerate(calls) if c == "cpu"]
    assert len(samples) == 2
    assert "clock" in calls[:samples[0]] and "clock" in calls[samples[1] + 1:], calls
