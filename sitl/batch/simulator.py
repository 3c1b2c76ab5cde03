"""The in-process batch fleet simulator: the planning core on a discrete clock.

Theory of operation. Step ``t`` covers ``[t, t+1)``. At the start of a step
that is a decision epoch the strategy (DSA negotiation, the centralized
planner, or a baseline) gets every vehicle's situation and returns each one's
itinerary; then every vehicle flies ``v0 × step_s`` metres along the
obstacle-avoiding path to its committed target (``sitl.kinematics``, the model
the MAVLink SITL flies too), or observes it. An observation takes ``t_obs``
steps; it completes at the end of its last step and is logged as
``(t + 1, vehicle, target)``. By default a step is a decision epoch when some
vehicle has no committed target (``epoch="event"``): that is when the
commitment filter lets a negotiation change what any vehicle does.
``epoch="periodic"`` negotiates every ``epoch_s`` instead. Everything random
comes from the seed, so a seed reproduces a run exactly.

With a ``sitl.batch.timeline.Timeline`` the mission changes at scheduled steps: the
simulator carries its state over to the new problem by target id, drops lost
vehicles, starts joining ones at home, calls ``strategy.reconfigure`` and
takes a decision at that step; the log then numbers targets by the timeline's
catalogue, so a target keeps one number for the whole run.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field, replace
from typing import Mapping, Protocol, Sequence

import numpy as np

from agentd.model.mission import Point
from agentd.model.problem import Problem
from agentd.negotiation import PatrolNegotiator, make_negotiator
from agentd.negotiation.dsa import Done, Negotiator, Plan, Proposal, Send
from agentd.planning.central import plan_fleet
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd.planning.micro import best_plan
from sitl.batch.timeline import Revision, Timeline, static_timeline
from sitl.kinematics import advance


class Strategy(Protocol):
    """Decides every vehicle's itinerary at a decision epoch."""

    name: str

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]: ...

    def reconfigure(self, problem: Problem, *, vehicles: frozenset[int], now: int) -> None:
        """Switch to a new mission revision at step ``now``: ``problem`` is the new one, ``vehicles`` the live fleet.

        Target indices may differ from the previous problem's (ids are stable);
        the simulator has already remapped every itinerary it passes in.
        """
        ...


@dataclass
class NegotiationStats:
    epochs: int = 0
    replans: int = 0
    collisions: int = 0
    incomplete: int = 0
    planner_calls: int = 0


@dataclass(frozen=True, kw_only=True)
class LinkModel:
    """How the simulated V2V network mistreats proposals (each message independently)."""

    drop: float = 0.0  # probability a proposal is lost
    delay: float = 0.0  # probability it arrives one exchange late (stale)
    reorder: bool = False  # shuffle each inbox

    def __post_init__(self) -> None:
        for name in ("drop", "delay"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"link {name} must be in [0, 1], got {v}")


class DsaStrategy:
    """Every vehicle runs its own ``Negotiator``; rounds are exchanged synchronously over a ``LinkModel``."""

    name = "decentralized"

    def __init__(self, problem: Problem, seed: int, *, link: LinkModel | None = None, max_expansions: int = 48,
                 p: float | None = None, n_neg: int | None = None) -> None:
        self.problem = problem
        self.seed = seed
        self._options = {"max_expansions": max_expansions, "p": p, "n_neg": n_neg}
        self.vehicles = sorted(problem.homes)
        self.negotiators = {
            vid: Negotiator(problem, vid, rng=random.Random(f"{seed}/dsa/{vid}"), max_expansions=max_expansions,
                            p=p, n_neg=n_neg)
            for vid in self.vehicles
        }
        self.link = link or LinkModel()
        self.net_rng = random.Random(f"{seed}/net")
        self.stats = NegotiationStats()
        self.exchanges: list[int] = []  # proposal exchanges each epoch took
        self._epoch = 0
        self._late: dict[int, list[Proposal]] = {vid: [] for vid in self.vehicles}

    def reconfigure(self, problem: Problem, *, vehicles: frozenset[int], now: int) -> None:
        """A new Negotiator per live vehicle for the new problem, each keeping its RNG; a joiner gets a fresh one.

        Proposals still in flight name the old target indices: they are dropped,
        as a daemon drops messages of a superseded mission revision.
        """
        self.problem = problem
        self.vehicles = sorted(vehicles)
        self.negotiators = {
            vid: Negotiator(problem, vid, rng=(self.negotiators[vid].rng if vid in self.negotiators
                                               else random.Random(f"{self.seed}/dsa/{vid}")), **self._options)
            for vid in self.vehicles
        }
        self._late = {vid: [] for vid in self.vehicles}

    def _deliver(self, sent: Mapping[int, Proposal], to: int) -> list[Proposal]:
        inbox, self._late[to] = self._late[to], []
        link, rng = self.link, self.net_rng
        for src, prop in sent.items():
            if src == to:
                continue
            if link.drop and rng.random() < link.drop:
                continue
            if link.delay and rng.random() < link.delay:
                self._late[to].append(prop)
                continue
            inbox.append(prop)
        if link.reorder:
            rng.shuffle(inbox)
        return inbox

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]:
        self.stats.epochs += 1
        epoch = self._epoch
        self._epoch += 1
        actions: dict[int, Send | Plan | Done] = {
            vid: self.negotiators[vid].begin(epoch=epoch, now=now, situation=situations[vid],
                                             previous=previous.get(vid), last_obs=last_obs)
            for vid in self.vehicles}
        outcome, exchanges = _exchange(self, actions, frozenset(self.vehicles))
        self.exchanges.append(exchanges)
        return outcome


class NegotiatorStrategy:
    """Every vehicle runs the mission's negotiator (``agentd.negotiation.make_negotiator``), exchanged over a ``LinkModel``.

    The same driving loop as ``DsaStrategy`` (``_exchange``) for any negotiator of the seam.
    """

    def __init__(self, problem: Problem, seed: int, *, kind: str, link: LinkModel | None = None,
                 max_expansions: int = 48) -> None:
        self.problem = problem
        self.name = kind
        self.kind = kind
        self.seed = seed
        self.max_expansions = max_expansions
        self.vehicles = sorted(problem.homes)
        self.negotiators = {vid: make_negotiator(kind, problem, vid, rng=random.Random(f"{seed}/{kind}/{vid}"),
                                                 max_expansions=max_expansions) for vid in self.vehicles}
        self.link = link or LinkModel()
        self.net_rng = random.Random(f"{seed}/net")
        self.stats = NegotiationStats()
        self._epoch = 0
        self._late: dict[int, list[Proposal]] = {vid: [] for vid in self.vehicles}

    _deliver = DsaStrategy._deliver

    def reconfigure(self, problem: Problem, *, vehicles: frozenset[int], now: int) -> None:
        """The mission changed (targets, zones, rates) or the fleet did: lost vehicles are known gone."""
        self.problem = problem
        for vid in sorted(set(self.negotiators) - vehicles):
            del self.negotiators[vid]
        for vid in sorted(vehicles - set(self.negotiators)):
            self.negotiators[vid] = make_negotiator(self.kind, problem, vid, rng=random.Random(f"{self.seed}/{self.kind}/{vid}"),
                                                    max_expansions=self.max_expansions)
            self._late.setdefault(vid, [])
        self._late = {vid: [] for vid in self.negotiators}  # in-flight proposals name the old target indices
        for neg in self.negotiators.values():
            neg.known.clear()  # the same: the next exchange tells everyone's claims again, lost vehicles are gone
            if isinstance(neg, PatrolNegotiator):
                neg.rebase(problem)
            else:
                neg.problem = problem

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]:
        self.stats.epochs += 1
        epoch = self._epoch
        self._epoch += 1
        alive = frozenset(situations)
        actions: dict[int, Send | Plan | Done] = {
            vid: self.negotiators[vid].begin(epoch=epoch, now=now, situation=situations[vid],
                                             previous=previous.get(vid), last_obs=last_obs, alive=alive,
                                             peers=situations)
            for vid in sorted(situations)}
        return _exchange(self, actions, alive)[0]


def _exchange(strategy: "DsaStrategy | NegotiatorStrategy", actions: dict[int, Send | Plan | Done],
              alive: frozenset[int]) -> tuple[dict[int, Itinerary], int]:
    """Drive every negotiator to Done: send, deliver over the link, feed back, plan on request (memoised).

    Returns each vehicle's outcome and the number of proposal exchanges it took.
    The planner is pure, so a request repeated within the epoch is answered from the memo.
    """
    memo: dict[tuple[int, frozenset[int]], Itinerary] = {}
    outcome: dict[int, Itinerary] = {}
    exchanges = 0
    stats = strategy.stats
    while len(outcome) < len(actions):
        exchanges += 1
        sent = {vid: a.proposal for vid, a in actions.items() if isinstance(a, Send)}
        for vid in sorted(actions):
            if vid in outcome:
                continue
            action = strategy.negotiators[vid].on_proposals(strategy._deliver(sent, vid), alive=alive)
            while isinstance(action, Plan):
                key = (vid, action.request.candidates)
                planned = memo.get(key)
                if planned is None:
                    planned = best_plan(strategy.problem, action.request)
                    memo[key] = planned
                    stats.planner_calls += 1
                action = strategy.negotiators[vid].on_plan(planned)
            if isinstance(action, Done):
                outcome[vid] = action.outcome.itinerary
                stats.replans += action.outcome.replans
                stats.collisions += action.outcome.collisions
                stats.incomplete += int(not action.outcome.complete)
            actions[vid] = action
    return outcome, exchanges


class CentralStrategy:
    name = "centralized"

    def __init__(self, problem: Problem, *, passes: int = 2, max_expansions: int = 48) -> None:
        self.problem = problem
        self.passes = passes
        self.max_expansions = max_expansions
        self.stats = NegotiationStats()

    def reconfigure(self, problem: Problem, *, vehicles: frozenset[int], now: int) -> None:
        """Plan on the new problem; the fleet is whoever the simulator passes to ``decide``."""
        self.problem = problem

    def decide(self, now: int, situations: Mapping[int, VehicleSituation], previous: Mapping[int, Itinerary],
               last_obs: Sequence[int]) -> dict[int, Itinerary]:
        self.stats.epochs += 1
        self.stats.planner_calls += self.passes * len(situations)
        return plan_fleet(self.problem, now, situations, previous, last_obs, passes=self.passes,
                          max_expansions=self.max_expansions)


@dataclass
class _Vehicle:
    vid: int
    position: Point
    fuel: float
    itinerary: Itinerary
    at_target: int | None = None
    path: list[Point] = field(default_factory=list)  # remaining waypoints to the committed target
    observing_until: int | None = None


@dataclass(frozen=True, kw_only=True)
class SimResult:
    strategy: str
    horizon: int
    log: tuple[tuple[int, int, int], ...]  # (t_done, vehicle, target)
    trajectories: np.ndarray  # (horizon + 1, n_vehicles, 2) positions at the start of each step
    vehicles: tuple[int, ...]
    stats: NegotiationStats

    def observations(self) -> list[tuple[int, int]]:
        return [(t, k) for t, _, k in self.log]


def simulate(problem: Problem, strategy: Strategy, horizon: int, *, epoch: str = "event",
             timeline: Timeline | None = None) -> SimResult:
    """Fly the whole fleet for ``horizon`` steps under ``strategy``, applying ``timeline``'s revisions on time.

    With a timeline the log's target numbers are the timeline's catalogue
    indices (the same as the problem's when nothing is added or removed).
    """
    if epoch not in ("event", "periodic"):
        raise ValueError(f"epoch must be 'event' or 'periodic', got {epoch!r}")
    timeline = timeline or static_timeline(problem)
    if timeline.base is not problem:
        raise ValueError("the timeline was built for another problem")
    revisions = {r.step: r for r in timeline.revisions}
    if revisions and not callable(getattr(strategy, "reconfigure", None)):
        raise TypeError(f"strategy {strategy.name!r} cannot fly scheduled events: it has no reconfigure()")
    vids = list(timeline.vehicles)
    fleet = {vid: _Vehicle(vid=vid, position=problem.homes[vid], fuel=problem.fuel.capacity,
                           itinerary=Itinerary(vehicle=vid)) for vid in sorted(problem.homes)}
    last_obs = [0] * problem.n
    catalogue = [timeline.index[tid] for tid in problem.ids]  # problem index -> catalogue index
    log: list[tuple[int, int, int]] = []
    # positions at the start of each step, gathered as rows of plain tuples and made one array at
    # the end: a numpy item assignment per vehicle per step (~0.9 us each) cost twice as much
    nowhere = (np.nan, np.nan)  # while a vehicle is not flying
    rows: list[list[Point]] = []
    step_m = problem.v_step
    for t in range(horizon):
        revision = revisions.get(t)
        if revision is not None:
            last_obs = _revise(problem, revision, fleet, last_obs, t)
            problem = revision.problem
            catalogue = [timeline.index[tid] for tid in problem.ids]
            step_m = problem.v_step
            strategy.reconfigure(problem, vehicles=frozenset(fleet), now=t)
        rows.append([fleet[vid].position if vid in fleet else nowhere for vid in vids])
        free = any(not v.itinerary.committed for v in fleet.values())
        if revision is not None or (epoch == "event" and free) or (epoch == "periodic" and t % problem.epoch_steps == 0):
            situations = {vid: _situation(v) for vid, v in fleet.items()}
            previous = {vid: v.itinerary for vid, v in fleet.items()}
            decided = strategy.decide(t, situations, previous, tuple(last_obs))
            for vid, it in decided.items():
                _adopt(problem, fleet[vid], it)
        for v in fleet.values():
            head = v.itinerary.committed_target
            if head is None:
                continue
            if v.observing_until is None:
                if not v.path:  # already there when the step starts: the observation starts now
                    v.observing_until = t + problem.t_obs
                else:
                    moved = _follow(v, step_m)
                    v.fuel = max(0.0, v.fuel - moved * problem.fuel.burn_per_m)
                    if not v.path:
                        v.observing_until = t + 1 + problem.t_obs
                v.at_target = head if not v.path else None
            if v.observing_until is not None and v.observing_until <= t + 1:
                done = v.observing_until
                log.append((done, v.vid, catalogue[head]))
                last_obs[head] = done
                v.observing_until = None
                rest = v.itinerary.visits[1:]
                v.itinerary = Itinerary(vehicle=v.vid, visits=rest, committed=False)
    rows.append([fleet[vid].position if vid in fleet else nowhere for vid in vids])
    traj = np.array(rows, dtype=float).reshape(horizon + 1, len(vids), 2)
    stats = getattr(strategy, "stats", NegotiationStats())
    return SimResult(strategy=strategy.name, horizon=horizon, log=tuple(log), trajectories=traj,
                     vehicles=tuple(vids), stats=stats)


def _revise(old: Problem, revision: Revision, fleet: dict[int, _Vehicle], last_obs: Sequence[int],
            now: int) -> list[int]:
    """Carry the fleet over to ``revision``'s problem by target id; return the new last observations.

    A lost vehicle leaves the fleet; a joining one starts free at its home. A
    target added now counts as observed now (idleness 0). A vehicle committed
    to a removed target becomes free; one inside a new no-fly zone is moved to
    the nearest free point; a committed leg is re-routed and re-timed on a new map.
    """
    new = revision.problem
    for vid in revision.lost:
        del fleet[vid]
    for vid in sorted(revision.joined):
        fleet[vid] = _Vehicle(vid=vid, position=new.homes[vid], fuel=new.fuel.capacity, itinerary=Itinerary(vehicle=vid))
    remap = {k: new.index.get(tid) for k, tid in enumerate(old.ids)}
    new_map = new.geometry is not old.geometry
    for v in fleet.values():
        if new_map and hasattr(new.geometry, "nearest_free"):
            v.position = new.geometry.nearest_free(v.position)
        was = v.itinerary
        head_kept = was.committed and bool(was.visits) and remap[was.visits[0].target] is not None
        visits = tuple(replace(x, target=remap[x.target]) for x in was.visits if remap.get(x.target) is not None)
        v.at_target = None if v.at_target is None else remap[v.at_target]
        if was.committed and not head_kept:  # its target is gone: it is free, wherever it is
            v.path, v.observing_until = [], None
        elif head_kept and new_map and v.observing_until is None and v.path:
            target = new.positions[visits[0].target]
            v.path = list(new.geometry.path(v.position, target)[1:])
            arrive = now + new.steps_for(new.geometry.distance(v.position, target))
            visits = (replace(visits[0], arrive=arrive, done=arrive + new.t_obs), *visits[1:])
        v.itinerary = Itinerary(vehicle=v.vid, visits=visits, committed=head_kept, utility=was.utility,
                                exposure=was.exposure, flight_m=was.flight_m, span=was.span)
    return [last_obs[old.index[tid]] if tid in old.index else now for tid in new.ids]


def _situation(v: _Vehicle) -> VehicleSituation:
    committed: Visit | None = v.itinerary.head if v.itinerary.committed else None
    return VehicleSituation(vehicle=v.vid, position=v.position, fuel=v.fuel, committed=committed,
                            at_target=v.at_target)


def _adopt(problem: Problem, v: _Vehicle, it: Itinerary) -> None:
    old_head = v.itinerary.committed_target
    v.itinerary = it
    new_head = it.committed_target
    if new_head is None and old_head is not None and v.observing_until is None:  # released on the way: stop there
        v.path = []
    if new_head is not None and new_head != old_head:
        v.path = list(problem.geometry.path(v.position, problem.positions[new_head])[1:])
        v.observing_until = None
        if not v.path or v.position == problem.positions[new_head]:
            v.path = []


def _follow(v: _Vehicle, budget: float) -> float:
    """Fly up to ``budget`` metres along the remaining path; corners do not waste the step."""
    moved = 0.0
    while v.path and budget - moved > 1e-12:
        v.position, d, reached = advance(v.position, v.path[0], budget - moved)
        moved += d
        if reached:
            v.path.pop(0)
        else:
            break
    return moved
