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
from typing import Awaitable, Callable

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


class Inbox:
    """Proposals heard from peers, by (epoch, round), with a wake-up for waiters."""

    def __init__(self) -> None:
        self._by_round: dict[tuple[int, int], dict[int, Proposal]] = {}
        self._changed = asyncio.Event()
        self.latest: dict[int, Proposal] = {}

    def put(self, p: Proposal) -> None:
        self._by_round.setdefault((p.epoch, p.round), {})[p.vehicle] = p
        self.latest[p.vehicle] = p
        self._changed.set()

    def take(self, epoch: int, rnd: int) -> list[Proposal]:
        return list(self._by_round.get((epoch, rnd), {}).values())

    def forget_before(self, epoch: int) -> None:
        for key in [k for k in self._by_round if k[0] < epoch]:
            del self._by_round[key]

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
                    log.info("patrol.plan routes=%d predicted_eci=%.5f build_ms=%.0f", len(plan.groups), plan.predicted, ms)
        if self._building is None and neg.wanted is not None:
            inputs, target = neg.wanted, neg.problem
            neg.wanted = None

            def work():  # runs in a worker thread: the plan is pure computation
                t0 = time.perf_counter()
                return build_patrol(target, inputs), inputs.key, target, (time.perf_counter() - t0) * 1000.0

            self._building = asyncio.get_running_loop().run_in_executor(None, work)

    async def negotiate(self, *, epoch: int, now: int, situation: VehicleSituation, previous: Itinerary | None,
                        last_obs: list[int], alive: frozenset[int], problem: Problem, goal, library: Library,
                        deadline: float, valid: Callable[[Itinerary], bool],
                        peers: dict[int, VehicleSituation] | None = None,
                        gone: frozenset[int] = frozenset()) -> Outcome:
        """One epoch: every exchange of the negotiator (DSA: N_neg rounds + commit; patrol: one), before ``deadline``."""
        loop = asyncio.get_running_loop()
        began = loop.time()
        self.counters["epochs"] += 1
        self.inbox.forget_before(epoch - 1)
        self._patrol_plans(problem)
        if isinstance(self.negotiator, PatrolNegotiator):
            for vid in gone & set(self.negotiator.known):
                self.negotiator.forget(vid)
                log.info("patrol.peer_gone vehicle=%d (its last claims no longer block targets)", vid)
        action = self.negotiator.begin(epoch=epoch, now=now, situation=situation, previous=previous, last_obs=last_obs,
                                       alive=alive, peers=peers)
        exchanges = self.negotiator.exchanges
        while True:
            if isinstance(action, Send):
                started = loop.time()
                await self.publish(action.proposal)
                left = exchanges - action.proposal.round + 1
                until = min(started + self.round_timeout, started + max(0.0, deadline - started) / max(1, left))
                got = await self.inbox.wait_round(epoch, action.proposal.round, alive, until)
                heard = {p.vehicle for p in got if p.epoch == epoch and p.round == action.proposal.round}
                self.counters["rounds"] += 1
                if not alive <= heard:
                    self.counters["rounds_timed_out"] += 1
                self.last_round_ms.append((loop.time() - started) * 1000.0)
                del self.last_round_ms[:-200]
                action = self.negotiator.on_proposals(got, alive=alive)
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
                self.counters["yields"] += action.outcome.collisions if self.negotiator.kind == "patrol" else 0
                self.epoch_ms.append((loop.time() - began) * 1000.0)
                del self.epoch_ms[:-1000]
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
