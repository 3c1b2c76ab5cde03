"""Drives the mission's pure ``Negotiator`` (DSA or patrol) over the network for one decision epoch.

The driver is the only place where negotiation meets time and I/O: it
publishes each round's proposal, waits for the live peers' proposals of the
same (epoch, round) until they are all in or the round's time is up, runs each
``Plan`` request through the off-loop anytime planner with a cut, lets the
Broker pick from the candidates, and feeds everything back to the negotiator.
Proposals of other rounds are kept (a late one still refreshes what we know
of that peer); proposals for another mission revision are dropped and counted.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Awaitable, Callable

from agentd.daemon import heap
from agentd.daemon.library import Library, run_planner
from agentd.model.mission import Mission
from agentd.model.problem import Problem
from agentd.negotiation.base import Done, Negotiator, Outcome, Plan, Proposal, Send
from agentd.negotiation.patrol import PatrolNegotiator, build as build_patrol
from agentd.planning.broker import choose
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd import wire

log = logging.getLogger("agentd.negotiation")


def to_wire(p: Proposal, problem: Problem, mission: Mission, revision: int, sent_at: float) -> wire.Proposal:
    """A core proposal (indices, steps) as the wire message (target ids, mission seconds)."""
    it = p.itinerary
    return wire.Proposal(
        vehicle=p.vehicle, epoch=p.epoch, round=p.round, revision=revision,
        committed=problem.ids[it.visits[0].target] if it.committed and it.visits else None,
        itinerary=tuple(wire.Visit(target=problem.ids[v.target], eta=v.done * mission.step_s) for v in it.visits),
        utility=float(it.utility), sent_at=sent_at, taking=p.taking, plan=p.plan)


def from_wire(m: wire.Proposal, problem: Problem, mission: Mission) -> Proposal | None:
    """The wire proposal in core terms; None when it names targets this mission does not have."""
    visits = []
    for v in m.itinerary:
        k = problem.index.get(v.target)
        if k is None:
            return None
        done = int(round(v.eta / mission.step_s))
        visits.append(Visit(target=k, arrive=max(0, done - problem.t_obs), done=done))
    committed = m.committed is not None and bool(visits) and problem.ids[visits[0].target] == m.committed
    return Proposal(vehicle=m.vehicle, epoch=m.epoch, round=m.round, taking=m.taking, plan=m.plan,
                    itinerary=Itinerary(vehicle=m.vehicle, visits=tuple(visits), committed=committed, utility=m.utility))


@dataclass(frozen=True)
class Arrival:
    """When one peer proposal went through each stage, in this process's ``time.monotonic()`` seconds.

    ``sent``: the peer's publication (its ``sent_at`` on the shared clock, converted); ``received``: Zenoh's
    thread had the sample; ``handed``: our handler ran on the loop; ``put``: it was in the inbox. ``None`` where
    the transport cannot tell (the in-memory one).
    """

    sent: float | None
    received: float | None
    handed: float | None
    put: float


class Inbox:
    """Proposals heard from peers, by (epoch, round), with a wake-up for waiters."""

    def __init__(self) -> None:
        self._by_round: dict[tuple[int, int], dict[int, Proposal]] = {}
        self._changed = asyncio.Event()
        self.latest: dict[int, Proposal] = {}
        self.arrivals: dict[tuple[int, int], dict[int, Arrival]] = {}  # the first copy of each, for the epoch trace

    def put(self, p: Proposal, *, sent: float | None = None, received: float | None = None,
            handed: float | None = None) -> None:
        """File a peer's proposal; the optional times (``time.monotonic()``) only feed the epoch trace."""
        self._by_round.setdefault((p.epoch, p.round), {})[p.vehicle] = p
        self.latest[p.vehicle] = p
        self._changed.set()
        self.arrivals.setdefault((p.epoch, p.round), {}).setdefault(
            p.vehicle, Arrival(sent=sent, received=received, handed=handed, put=time.monotonic()))

    def take(self, epoch: int, rnd: int) -> list[Proposal]:
        return list(self._by_round.get((epoch, rnd), {}).values())

    def forget_before(self, epoch: int) -> None:
        for key in [k for k in self._by_round if k[0] < epoch]:
            del self._by_round[key]
        for key in [k for k in self.arrivals if k[0] < epoch]:
            del self.arrivals[key]

    async def wait_round(self, epoch: int, rnd: int, expected: frozenset[int], until: float) -> list[Proposal]:
        """Wait (loop time ``until`` at most) for every expected peer's proposal of (epoch, round)."""
        loop = asyncio.get_running_loop()
        while True:
            have = self._by_round.get((epoch, rnd), {})
            if expected <= set(have) or loop.time() >= until:
                return self.take(epoch, rnd) + [p for v, p in self.latest.items() if v not in have]
            self._changed.clear()
            try:
                async with asyncio.timeout_at(until):
                    await self._changed.wait()
            except TimeoutError:
                pass


TRACE_EPOCHS = 200  # epochs kept in the driver's trace (the status reply's ``epoch_trace``)
TRACE_FIELDS = ("epoch", "peers", "heard", "tick_lag_ms", "timer_ms", "begin_ms", "publish_ms", "wait_ms", "skew_ms",
                "last_flight_ms", "handoff_ms", "handoff_max_ms", "handler_ms", "wake_ms", "decide_ms", "epoch_ms",
                "exchange_ms")


class EpochTrace:
    """Where each epoch's negotiation time went, phase by phase (the last :data:`TRACE_EPOCHS` epochs).

    Observation only: the driver stamps ``time.monotonic()`` around what it does anyway, the inbox keeps each
    proposal's :class:`Arrival`. One row per epoch, the columns of :data:`TRACE_FIELDS` (ms; ``None`` where
    unknown); for a multi-round negotiator (DSA) the per-round phases are summed, the per-message ones
    (flight, hand-off, handler, skew) are the last round's:

    - ``tick_lag_ms``: the epoch's start on the shared clock -> ``negotiate`` began (epoch timer wake-up,
      perception queue, belief revision, scheduler; this lag differs between processes: it is the skew's source);
    - ``timer_ms``: the part of ``tick_lag_ms`` until the Reactive loop took the epoch tick off its queue (the
      epoch timer's wake-up and the queue); the rest is belief revision, the scheduler and the Reactive intention;
    - ``begin_ms``: began -> own proposal handed to the transport (plan install, ``Negotiator.begin``);
    - ``publish_ms``: the publish call (wire conversion, msgpack encode, Zenoh put);
    - ``wait_ms``: own publication done -> the wait for the peers returned;
    - ``skew_ms``: the last peer's publication - our own (> 0: we waited for a peer that had not yet sent);
    - ``last_flight_ms``: the proposal that arrived last: its publication -> Zenoh's thread had it;
    - ``handoff_ms`` / ``handoff_max_ms``: Zenoh's thread -> our handler on the loop (that proposal / the worst);
    - ``handler_ms``: handler start -> in the inbox (decode, validation, conversion);
    - ``wake_ms``: the last expected proposal in the inbox -> the waiting negotiation resumed;
    - ``decide_ms``: resumed -> outcome (``Negotiator.on_proposals`` and what follows);
    - ``epoch_ms``: began -> outcome (the ``negotiation_ms`` samples);
    - ``exchange_ms``: ``epoch_ms`` minus the time spent waiting for peers that had not yet published
      (``max(0, skew_ms)`` per round): the negotiation's own latency, free of the epoch timers' skew across
      processes. A round that timed out keeps its whole wait in it.
    """

    def __init__(self, size: int = TRACE_EPOCHS) -> None:
        self.rows: deque[tuple[float | int | None, ...]] = deque(maxlen=size)

    def record(self, row: dict[str, float | int | None]) -> None:
        self.rows.append(tuple(row.get(f) for f in TRACE_FIELDS))

    def snapshot(self, last: int | None = None) -> dict[str, object]:
        """Plain data for the status reply: ``{"fields": [...], "epochs": [[...], ...]}``, ms rounded to 1 us."""
        rows = list(self.rows)[-last:] if last else list(self.rows)
        return {"fields": list(TRACE_FIELDS),
                "epochs": [[round(v, 3) if isinstance(v, float) else v for v in r] for r in rows]}


def _ms(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else (b - a) * 1000.0


STALL_EPOCHS = 5  # a free vehicle without a new commitment for this many epochs is flagged as stalled


class NegotiationDriver:
    """One vehicle's negotiation runs, epoch after epoch."""

    def __init__(self, vehicle: int, negotiator: Negotiator, inbox: Inbox,
                 publish: Callable[[Proposal], Awaitable[None]], *, round_timeout: float,
                 plan_cut: float, slowdown_s: float = 0.0) -> None:
        self.vehicle = vehicle
        self.negotiator = negotiator
        self.inbox = inbox
        self.publish = publish
        self.round_timeout = round_timeout
        self.plan_cut = plan_cut
        self.slowdown_s = slowdown_s
        self.counters = {"epochs": 0, "rounds": 0, "rounds_timed_out": 0, "planner_calls": 0, "planner_cuts": 0,
                         "incomplete": 0, "cut_negotiations": 0, "patrol_plans": 0, "yields": 0, "stalls": 0}
        self.no_commitment_epochs = 0  # epochs in a row a free vehicle took no commitment it was not waiting for
        self.stalled = False
        self._building: asyncio.Future | None = None  # a patrol plan being built off the loop
        self.plan_ms: list[float] = []  # wall time of each patrol plan build
        self.last_round_ms: list[float] = []
        self.epoch_ms: list[float] = []  # wall time of each complete negotiation (all rounds), last 1000
        self.trace = EpochTrace()  # where each epoch's time went (status ``epoch_trace``)

    def _watch_stall(self, situation: VehicleSituation, outcome: Outcome, epoch: int) -> None:
        """Count epochs a free vehicle goes without a new commitment it was not waiting for; flag a stall."""
        if situation.committed is not None or outcome.itinerary.committed or outcome.waiting:
            if self.stalled:
                log.warning("negotiation.stall_over vehicle=%d epoch=%d after_epochs=%d", self.vehicle, epoch,
                            self.no_commitment_epochs)
            self.no_commitment_epochs, self.stalled = 0, False
            return
        self.no_commitment_epochs += 1
        if self.no_commitment_epochs >= STALL_EPOCHS and not self.stalled:
            self.stalled = True
            self.counters["stalls"] += 1
            log.warning("negotiation.stalled vehicle=%d epoch=%d no_new_commitment_epochs=%d incomplete=%d",
                        self.vehicle, epoch, self.no_commitment_epochs, self.counters["incomplete"])

    def _patrol_plans(self, problem: Problem) -> None:
        """Install a patrol plan built off the loop; start building the one the negotiator wants."""
        neg = self.negotiator
        if not isinstance(neg, PatrolNegotiator):
            return
        if neg.problem is not problem:  # a zone changed the legs: the plan is rebuilt over the new ones
            neg.rebase(problem)
        job = self._building
        if job is not None and job.done():
            self._building = None
            if job.exception() is not None:
                log.error("patrol.plan_failed error=%s", job.exception())
            else:
                plan, key, built_on, ms = job.result()
                if built_on is neg.problem:
                    neg.install(plan, key)
                    self.counters["patrol_plans"] += 1
                    self.plan_ms.append(ms)
                    del self.plan_ms[:-50]
                    slot = plan.slot(self.vehicle)
                    ids = neg.problem.ids
                    log.info("patrol.plan routes=%d predicted_eci=%.5f build_ms=%.0f digest=%s my_route=%s with=%s",
                             len(plan.groups), plan.predicted, ms, neg.plan_digest,
                             ",".join(ids[k] for k in slot[0].route) if slot else "-",
                             ",".join(map(str, slot[0].vehicles)) if slot else "-")
        if self._building is None and neg.wanted is not None:
            inputs, target = neg.wanted, neg.problem
            neg.wanted = None

            def work():  # runs in a worker thread: the plan is pure computation
                t0 = time.perf_counter()
                plan = build_patrol(target, inputs)
                ms = (time.perf_counter() - t0) * 1000.0
                heap.release()  # what the tour solver freed, in this thread's arena (agentd.daemon.heap)
                return plan, inputs.key, target, ms

            self._building = asyncio.get_running_loop().run_in_executor(None, work)

    def _trace_round(self, row: dict[str, float | int | None], sums: dict[str, float], epoch: int, rnd: int,
                     alive: frozenset[int], heard: set[int], t_send: float, t_pub: float, t_woke: float) -> float | None:
        """Fill ``row`` with one exchange's phases; return its skew (s; last peer publication - ours), if known."""
        arrivals = {v: a for v, a in self.inbox.arrivals.get((epoch, rnd), {}).items() if v in alive}
        sums["publish_ms"] += (t_pub - t_send) * 1000.0
        sums["wait_ms"] += (t_woke - t_pub) * 1000.0
        row["heard"] = len(heard & alive)
        if not arrivals:
            return None
        last = max(arrivals.values(), key=lambda a: a.put)
        if alive <= heard:
            sums["wake_ms"] += (t_woke - max(t_pub, last.put)) * 1000.0
        sent = [a.sent for a in arrivals.values() if a.sent is not None]
        skew = max(sent) - t_send if sent else None
        handoffs = [a.handed - a.received for a in arrivals.values() if a.handed is not None and a.received is not None]
        row.update(skew_ms=None if skew is None else skew * 1000.0, last_flight_ms=_ms(last.sent, last.received),
                   handoff_ms=_ms(last.received, last.handed), handler_ms=_ms(last.handed, last.put),
                   handoff_max_ms=max(handoffs) * 1000.0 if handoffs else None)
        return skew

    async def negotiate(self, *, epoch: int, now: int, situation: VehicleSituation, previous: Itinerary | None,
                        last_obs: list[int], alive: frozenset[int], problem: Problem, goal, library: Library,
                        deadline: float, valid: Callable[[Itinerary], bool],
                        peers: dict[int, VehicleSituation] | None = None,
                        gone: frozenset[int] = frozenset(), scheduled_at: float | None = None,
                        dequeued_at: float | None = None, unobserved: int | None = None,
                        members: frozenset[int] | None = None) -> Outcome:
        """One epoch: every exchange of the negotiator (DSA: N_neg rounds + commit; patrol: one), before ``deadline``.

        ``scheduled_at`` (``time.monotonic()``) is when the epoch began on the shared clock, ``dequeued_at`` when its
        tick left the perception queue; they only feed the trace.
        """
        loop = asyncio.get_running_loop()
        began = loop.time()
        t_began = time.monotonic()
        row: dict[str, float | int | None] = {"epoch": epoch, "peers": len(alive), "tick_lag_ms": _ms(scheduled_at, t_began),
                                             "timer_ms": _ms(scheduled_at, dequeued_at)}
        sums = {"publish_ms": 0.0, "wait_ms": 0.0, "wake_ms": 0.0}
        skew_total = 0.0
        t_first_send: float | None = None
        t_decide: float | None = None
        self.counters["epochs"] += 1
        self.inbox.forget_before(epoch - 1)
        self._patrol_plans(problem)
        if isinstance(self.negotiator, PatrolNegotiator):
            self.negotiator.unobserved = unobserved
            for vid in gone & set(self.negotiator.known):
                self.negotiator.forget(vid)
                log.info("patrol.peer_gone vehicle=%d (its last claims no longer block targets)", vid)
        stale = getattr(self.negotiator, "stale_plans", 0)
        rescues = getattr(self.negotiator, "rescues", 0)
        action = self.negotiator.begin(epoch=epoch, now=now, situation=situation, previous=previous, last_obs=last_obs,
                                       alive=alive, peers=peers, members=members)
        if getattr(self.negotiator, "stale_plans", 0) > stale:
            k, idle, gap, held = self.negotiator.stale_reason  # type: ignore[attr-defined]
            log.info("patrol.plan_stale epoch=%d target=%s idle_steps=%d planned_gap_steps=%.1f held_until=%s "
                     "(a target waited far past its planned gap: planning again)", epoch,
                     self.negotiator.problem.ids[k], idle, gap, held)  # type: ignore[attr-defined]
        if getattr(self.negotiator, "rescues", 0) > rescues:
            k, idle = self.negotiator.rescue_of  # type: ignore[attr-defined]
            log.warning("patrol.rescue epoch=%d target=%s idle_steps=%d (stale: I can observe it soonest, going now)",
                        epoch, self.negotiator.problem.ids[k], idle)  # type: ignore[attr-defined]
        exchanges = self.negotiator.exchanges
        while True:
            if isinstance(action, Send):
                started = loop.time()
                t_send = time.monotonic()
                t_first_send = t_send if t_first_send is None else t_first_send
                await self.publish(action.proposal)
                t_pub = time.monotonic()
                left = exchanges - action.proposal.round + 1
                until = min(started + self.round_timeout, started + max(0.0, deadline - started) / max(1, left))
                got = await self.inbox.wait_round(epoch, action.proposal.round, alive, until)
                t_woke = time.monotonic()
                heard = {p.vehicle for p in got if p.epoch == epoch and p.round == action.proposal.round}
                self.counters["rounds"] += 1
                if not alive <= heard:
                    self.counters["rounds_timed_out"] += 1
                self.last_round_ms.append((loop.time() - started) * 1000.0)
                del self.last_round_ms[:-200]
                skew = self._trace_round(row, sums, epoch, action.proposal.round, alive, heard, t_send, t_pub, t_woke)
                skew_total += max(0.0, skew) * 1000.0 if skew is not None and alive <= heard else 0.0
                t_decide = time.monotonic()
                replans = getattr(self.negotiator, "disagreement_replans", 0)
                action = self.negotiator.on_proposals(got, alive=alive)
                if getattr(self.negotiator, "disagreement_replans", 0) > replans:
                    log.info("patrol.plans_disagree epoch=%d (peers kept announcing another plan: planning again)",
                             epoch)
            elif isinstance(action, Plan):
                rounds_left = exchanges - self.negotiator.round + 1
                share = max(0.0, deadline - loop.time()) / max(1, rounds_left)
                cut_at = loop.time() + min(self.plan_cut, share / 2)
                run = await run_planner(problem, action.request, cut_at, slowdown_s=self.slowdown_s)
                self.counters["planner_calls"] += 1
                self.counters["planner_cuts"] += int(run.cut)
                if run.candidates:
                    library.fill(run.candidates)
                picked = choose(run.candidates, goal, valid, problem.rank) or Itinerary(
                    vehicle=self.vehicle, visits=(situation.committed,) if situation.committed else (),
                    committed=situation.committed is not None)
                action = self.negotiator.on_plan(picked)
            elif isinstance(action, Done):
                self._patrol_plans(problem)
                self.counters["incomplete"] += int(not action.outcome.complete)
                self._watch_stall(situation, action.outcome, epoch)
                if isinstance(self.negotiator, PatrolNegotiator) and action.outcome.collisions:
                    self.counters["yields"] += action.outcome.collisions
                    if self.negotiator.last_yield is not None:
                        k, peer, why = self.negotiator.last_yield
                        log.info("patrol.yield epoch=%d target=%s to=%d because=%s", epoch, problem.ids[k], peer, why)
                        self.negotiator.last_yield = None
                self.epoch_ms.append((loop.time() - began) * 1000.0)
                del self.epoch_ms[:-1000]
                t_done = time.monotonic()
                epoch_ms = (t_done - t_began) * 1000.0
                row.update(sums, begin_ms=_ms(t_began, t_first_send), epoch_ms=epoch_ms,
                           decide_ms=_ms(t_decide, t_done) if t_first_send is not None else None,
                           exchange_ms=epoch_ms - skew_total)
                self.trace.record(row)
                return action.outcome


STALL_EPOCHS = 5  # a free vehicle without a new commitment for this many epochs is flagged as stalled


def percentiles(values: list[float]) -> dict[str, float]:
    """p50/p90/p99/max of a sample (empty dict for no sample)."""
    if not values:
        return {}
    v = sorted(values)

    def q(p: float) -> float:
        return v[min(len(v) - 1, int(math.ceil(p * len(v))) - 1)]

    return {"n": len(v), "p50": q(0.50), "p90": q(0.90), "p99": q(0.99), "max": v[-1]}


def epoch_of(mission_time: float, epoch_s: float) -> int:
    """Decision epochs are numbered from mission time 0 on the shared clock."""
    return int(math.floor(mission_time / epoch_s + 1e-9))
