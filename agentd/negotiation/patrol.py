"""The patrol negotiator: every vehicle flies its slot of a shared patrol plan; one exchange per epoch.

Theory of operation. Each vehicle derives the fleet's patrol plan itself
(``agentd.planning.patrol``: routes, vehicles per route, each vehicle's slot
and schedule) from what every vehicle knows alike: the mission, the members
(itself and the peers it sees alive) and where each member is (its last
proposal's committed visit, else its home). The plan is rebuilt when the
members or the mission's event rates change; the rebuild is aligned to a
multiple of ``align`` epochs so that vehicles noticing a change a little apart
still rebuild from the same instant.

Each epoch is one exchange. ``begin`` announces the vehicle's committed visit
(if any) and its *next* scheduled visit; ``on_proposals`` takes the peers'
announcements (any that arrived; a peer not heard this epoch is planned
around with its last known proposal, late ones included) and decides:

- a free vehicle whose next visit's departure time has come takes it as its
  new commitment, unless a peer holds a better claim on the same target at
  about the same time (a committed visit beats a planned one, then the earlier
  completion, then the lower id); then it yields and moves on to the next
  position of its route, to be taken at the next epoch;
- a vehicle early for its slot holds (waits) where it is: the spacing in time
  is what keeps every target's gap at cycle / vehicles;
- a committed vehicle keeps its commitment.

Commitments never wait for a complete round: a stalled link delays what a
vehicle knows of its peers, not its own schedule. Two vehicles can claim one
target only if their plans disagree (different members or starts) and they do
not hear each other; the first proposal that gets through resolves it.

What a lossy, slow or cut link adds (docs/MODEL.md, "Guarantees and bounds"):
a peer's claim that nothing beat stays its held commitment even if its next
proposal never comes (``_settle_claims``); a peer back in sight is heard before
anything new is taken (``_unheard_rejoiner``, at most ``REJOIN_WAIT_EPOCHS``);
two vehicles that both hold one target (each half of a healed cut took it) leave
it to the one completing first (``_held_first_by``); plans ignore observations
younger than ``lag`` steps, and every proposal carries a digest of its plan's
inputs so that peers flying different plans notice and plan again together
(``_note_digests``); a target far later than its plan said (stale) makes every
vehicle plan again, and the member that can observe it soonest flies there at
once (``_take_up``), since plans can disagree with equal digests.
"""

from __future__ import annotations

import enum
import zlib
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

from agentd.errors import PlanningError
from agentd.model.problem import Problem
from agentd.negotiation.base import Action, Done, Outcome, Proposal, Send
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd.planning.patrol import PatrolPlan, Start, next_visit, plan_patrol


STALE_FACTOR = 2.5  # a target unobserved this many times its planned gap means the plans disagree
STALE_SLACK_STEPS = 30  # ... and at least this many steps past it (short gaps of a dense fleet are noisy)
# A held visit may complete this many steps after its planned completion before its target counts as stale:
# a first leg starts with a take-off and a climb to the vehicle's altitude layer, which the leg table does
# not model (vehicle 16 of 16 climbs to 135 m at 3 m/s: 45 s).
HELD_LATE_STEPS = 120
REJOIN_WAIT_EPOCHS = 3  # a peer back in sight: take nothing new until its proposal arrived, at most this long
DISAGREE_EPOCHS = 3  # a peer announcing another plan this many epochs in a row: plan again together
DISAGREE_REPLAN_EPOCHS = 10  # ... at most once per this many epochs
RESUME_QUIET_EPOCHS = 2  # back from missed epochs (a freeze, a stall): no stale-target rescue for this many


class State(enum.Enum):
    IDLE = "idle"
    AWAIT_PROPOSALS = "await_proposals"


@dataclass(frozen=True, kw_only=True)
class PlanInputs:
    """Everything a patrol plan is built from; equal inputs give equal plans on every vehicle."""

    key: tuple[object, ...]
    now: int
    starts: Mapping[int, Start]
    last_obs: tuple[int, ...] = ()  # each target's last observation (shared by the fleet)
    margin: int = 0  # steps per visit allowed beyond the leg (plan_patrol)


Builder = Callable[[Problem, PlanInputs], PatrolPlan]


def digest(inputs: PlanInputs) -> int:
    """A 32-bit digest of the plan's structure inputs, the same on every vehicle for the same ones (in proposals).

    Members, rates, starts, instant and margin, not the observations: those
    differ after a partition (each half saw only its own) until every target
    has been observed again, and no re-plan can make them agree sooner; a
    digest over them made the healed halves re-plan (and rejoin their slots)
    over and over, which starved a target past the field-link bound.
    """
    starts = tuple((v, s.ready, s.at, s.steps_to) for v, s in sorted(inputs.starts.items()))
    text = repr((inputs.key, inputs.now, starts, inputs.margin))
    return zlib.crc32(text.encode())


def build(problem: Problem, inputs: PlanInputs) -> PatrolPlan:
    """Build the plan for ``inputs`` (what the batch simulator calls inline and the daemon off its loop)."""
    return plan_patrol(problem, inputs.starts, inputs.now, last_obs=inputs.last_obs or None, margin=inputs.margin)


class PatrolNegotiator:
    """One vehicle's side of the patrol negotiation (pure: no I/O, no clock; time comes in as steps)."""

    kind = "patrol"
    exchanges = 1

    def __init__(self, problem: Problem, vehicle: int, *, align: int = 1, slack: int = 2, margin: int = 0,
                 lag: int = 0, builder: Builder | None = build) -> None:
        if vehicle not in problem.homes:
            raise PlanningError(f"vehicle {vehicle} is not in the mission")
        if align < 1 or slack < 0 or margin < 0 or lag < 0:
            raise PlanningError(f"align must be >= 1, slack, margin and lag >= 0, got {align}, {slack}, {margin}, {lag}")
        self.problem = problem
        self.vehicle = vehicle
        self.align = align
        self.slack = slack
        self.margin = margin
        self.lag = lag  # steps an observation may still be in flight to some peer: plans ignore younger ones
        self.unobserved: int | None = None  # last_obs values <= this mean "not observed yet" (set by the driver)
        self.builder = builder  # None: the driver builds plans itself (``wanted`` / ``install``)
        self.plan: PatrolPlan | None = None
        self.plan_key: tuple[object, ...] | None = None
        self.wanted: PlanInputs | None = None  # a plan the driver should build off-line
        self.known: dict[int, Itinerary] = {}
        self._stamps: dict[int, tuple[int, int]] = {}
        self.state = State.IDLE
        self._epoch = -1
        self._now = 0
        self._situation: VehicleSituation | None = None
        self._pos: int | None = None  # route position of my last taken visit (None: join my slot)
        self._next: tuple[int, int, int] | None = None  # (route position, target, scheduled completion)
        self._collisions = 0
        self._taking: dict[int, int] = {}  # epoch of each peer's latest proposal taking a new commitment
        self._gaps: dict[int, float] = {}  # the plan's longest planned gap per target
        self._first: dict[int, int] = {}  # the step each target's first visit under the plan completes
        self._installed_at = 0
        self._members: frozenset[int] = frozenset()  # the peers in sight at the last epoch
        self._rejoined: dict[int, int] = {}  # epoch each peer in sight came (back) into sight
        self._obs: list[int] = []  # each target's last observation as seen at the last epoch
        self._obs_before: list[int] = []  # ... and the one before it
        self.plan_inputs: PlanInputs | None = None  # the inputs of the plan I fly (or am building)
        self.plan_digest: int | None = None  # ... and their digest
        self._disagree_from: int | None = None  # first epoch of the current run of epochs with a disagreeing peer
        self._forced_at = -DISAGREE_REPLAN_EPOCHS
        self._replan_gap = DISAGREE_REPLAN_EPOCHS  # epochs between re-plans for a disagreement (doubles if uncured)
        self.disagreements = 0  # epochs in which a peer heard announced another plan
        self.disagreement_replans = 0  # plans dropped because peers kept announcing other plans
        self.stale_plans = 0  # plans dropped because a target waited far past its planned gap
        self.stale_reason: tuple[int, int, float, int | None] | None = None  # target, idle, gap (steps), held until
        self.rejoin_waits = 0  # epochs a due visit waited for a peer back in sight to be heard
        self.released = 0  # commitments let go because a peer heard holds the same target and completes first
        self.last_yield: tuple[int, int, str] | None = None  # my last yield: target, the peer it went to, why
        self._views: Mapping[int, VehicleSituation] = {}  # what I know of each peer's situation (the last epoch)
        self._pool: frozenset[int] = frozenset()  # the members of the last epoch (in sight or within their grace)
        self._rescue: tuple[int, int] | None = None  # a stale target I fly to first, and its last observation then
        self._quiet_until = 0  # no rescue before this epoch (I missed epochs; my knowledge is catching up)
        self.rescues = 0  # stale targets I flew to first, as the member that could observe them soonest
        self.rescue_of: tuple[int, int] | None = None  # the last one: target, steps unobserved (for the driver's log)

    @property
    def epoch(self) -> int:
        return self._epoch

    @property
    def round(self) -> int:
        return 1

    # ---------------------------------------------------------------- the plan

    def _key(self, members: Sequence[int], now: int) -> tuple[object, ...]:
        rates = tuple(m.p_at(now) for m in self.problem.utility.models)
        return (tuple(members), rates)

    def _start(self, vid: int, now: int, view: VehicleSituation | None) -> Start:
        """Where ``vid`` starts a plan made at ``now``, from what every member knows alike of it."""
        pb = self.problem
        committed = view.committed if view is not None else None
        if committed is None:  # what it announced last, if its view did not say
            it = self.known.get(vid)
            if it is not None and it.committed and it.visits:
                committed = it.visits[0]
        if committed is not None:
            return Start(vehicle=vid, ready=max(now, committed.done), at=committed.target)
        if view is not None and view.at_target is not None:
            return Start(vehicle=vid, ready=now, at=view.at_target)
        where = view.position if view is not None else pb.homes[vid]
        return Start(vehicle=vid, ready=now, steps_to=tuple(pb.legs_from(where)[1]))

    def _refresh_plan(self, epoch: int, now: int, situation: VehicleSituation, alive: frozenset[int],
                      views: Mapping[int, VehicleSituation], last_obs: Sequence[int]) -> None:
        """Plan anew when the members or the rates changed (on an aligned epoch).

        The starts come from what every member knows alike: announced
        commitments, and positions as published in states (my own included,
        when the driver passes my last published one), so equal knowledge gives
        equal plans. Waiting to hear every member first would make vehicles plan
        at different instants, which disagrees more than a missed announcement.
        """
        members = sorted({self.vehicle} | {v for v in alive if v in self.problem.homes})
        key = self._key(members, now)
        if key == self.plan_key or epoch % self.align:
            return
        mine = situation if situation.committed is not None else views.get(self.vehicle, situation)
        starts = {v: self._start(v, now, mine if v == self.vehicle else views.get(v)) for v in members}
        inputs = PlanInputs(key=key, now=now, starts=starts, last_obs=self._settled_obs(now), margin=self.margin)
        self.plan_inputs, self.plan_digest = inputs, digest(inputs)
        if self.builder is None:  # the driver builds it; until then I fly the old one, the digest says the new
            self.wanted, self.plan_key = inputs, key
            return
        self.install(self.builder(self.problem, inputs), key)

    def _see_obs(self, last_obs: Sequence[int]) -> None:
        if len(self._obs) != len(last_obs):
            self._obs, self._obs_before = list(last_obs), list(last_obs)
            return
        for k, t in enumerate(last_obs):
            if t != self._obs[k]:
                self._obs_before[k], self._obs[k] = self._obs[k], t

    def _settled_obs(self, now: int) -> tuple[int, ...]:
        """Each target's last observation older than ``lag`` steps: one every peer has received by now.

        An observation made just before a re-plan reaches the observer at once
        and its peers a link delay later; planning from it would let equal
        knowledge differ by what is in flight. Younger ones give way to the one
        before them, as seen by every vehicle alike. A target not observed yet
        counts from mission time 0 on every vehicle: each one's own "not yet"
        value is when it accepted the mission, which differs by seconds.
        """
        settled = (t if t <= now - self.lag else before for t, before in zip(self._obs, self._obs_before))
        never = self.unobserved
        return tuple(0 if never is not None and t <= never else t for t in settled)

    def _note_digests(self, heard: Iterable[Proposal]) -> None:
        """Count epochs in which a peer heard flies another plan; if it goes on, plan again (all at once).

        An epoch with no digest heard (proposals lost) neither breaks nor
        extends a run. A disagreement that re-planning does not cure (a peer
        that sees other members over an asymmetric link, a peer flying another
        copy of the mission) is re-planned ever less often: the gap doubles up
        to 16 x ``DISAGREE_REPLAN_EPOCHS``, back to 1 x once the plans agree.
        """
        mine = self.plan_digest
        digests = [p.plan for p in heard if p.vehicle != self.vehicle and p.epoch == self._epoch and p.plan is not None]
        if mine is None or not digests:
            return
        if all(d == mine for d in digests):
            self._disagree_from, self._replan_gap = None, DISAGREE_REPLAN_EPOCHS
            return
        self.disagreements += 1
        if self._disagree_from is None:
            self._disagree_from = self._epoch
        if (self._epoch - self._disagree_from + 1 >= DISAGREE_EPOCHS
                and self._epoch - self._forced_at >= self._replan_gap):
            self.plan_key = None  # the next aligned epoch rebuilds it, from what we know alike by then
            if self._epoch - self._forced_at < 2 * self._replan_gap:  # the last one did not cure it
                self._replan_gap = min(16 * DISAGREE_REPLAN_EPOCHS, 2 * self._replan_gap)
            self._forced_at = self._epoch
            self._disagree_from = None
            self.disagreement_replans += 1

    def rebase(self, problem: Problem) -> None:
        """The mission's geometry changed (a zone came or went): plan again over the new legs."""
        self.problem, self.plan_key = problem, None

    def forget(self, vehicle: int) -> None:
        """A peer known to be gone (landed, returned home, lost): its last claims no longer block anything."""
        self.known.pop(vehicle, None)
        self._stamps.pop(vehicle, None)
        self._taking.pop(vehicle, None)

    def _settle_claims(self, situation: VehicleSituation) -> None:
        """A peer's claim from a past epoch that nothing beat is its held commitment now.

        Its next proposal would say so itself; when that one never comes (the
        peer froze, its link dropped right after it claimed) the target must
        still be blocked as a held one is: the peer's autopilot is flying to it.
        Every vehicle applies the same rule to the same proposals, so they agree
        on who holds what without the peer. A claim that lost is dropped.
        """
        settled: dict[int, bool] = {}
        for vid, epoch in self._taking.items():
            it = self.known.get(vid)
            if epoch < 0 or epoch >= self._epoch or it is None or not it.visits:
                continue
            claim = it.visits[0]
            mine = situation.committed
            lost = mine is not None and mine.target == claim.target
            for other, oit in self.known.items():
                if lost:
                    break
                if other == vid or not oit.visits or oit.visits[0].target != claim.target:
                    continue
                ov = oit.visits[0]
                lost = oit.committed or (self._taking.get(other) == epoch and (ov.done, other) < (claim.done, vid))
            settled[vid] = not lost
        for vid, won in settled.items():
            it = self.known[vid]
            self.known[vid] = Itinerary(vehicle=vid, visits=it.visits[:1] if won else (), committed=won)
            self._taking[vid] = -1

    def _note_members(self, members: frozenset[int]) -> None:
        for vid in members - self._members - {self.vehicle}:
            self._rejoined[vid] = self._epoch
        for vid in self._members - members:
            self._rejoined.pop(vid, None)
        self._members = members

    def _unheard_rejoiner(self) -> int | None:
        """A peer back in sight (a healed cut, a start-up) whose claims I have not heard since: wait for it.

        Its liveliness and states can reach me before its first proposal does;
        until then what I know of its claims is from before the cut, and taking
        a target now could take one it holds. Bounded: after
        ``REJOIN_WAIT_EPOCHS`` its last known proposal is taken as it stands.
        """
        for vid, since in sorted(self._rejoined.items()):
            if self._epoch - since >= REJOIN_WAIT_EPOCHS:
                continue
            if self._stamps.get(vid, (-1, -1))[0] < since:
                return vid
        return None

    def install(self, plan: PatrolPlan, key: tuple[object, ...]) -> None:
        """Adopt a plan built for ``key``; my slot is joined anew (a newer plan still wanted stays wanted)."""
        self.plan = plan
        if self.wanted is None or self.wanted.key == key:
            self.plan_key, self.wanted = key, None
        self._pos = self._next = None
        self._gaps = plan.planned_gaps()
        self._first = plan.first_visits()
        self._installed_at = self._now

    def _check_plan(self, now: int, last_obs: Sequence[int]) -> None:
        """Plan again if a target is far later than the plan said: the vehicles' plans must disagree.

        Plans derived from different knowledge (a partition healing, a late
        joiner) can leave a target to a vehicle that believes another has it.
        Every vehicle sees the same observations, so they all notice at about
        the same epoch and rebuild from what they now know alike.

        A target is due at the later of its last observation plus its planned
        gap and its first visit under the plan (when the plan was built from
        the vehicles' starts; else its installation plus the gap), and stale
        once it is ``late(gap) = max((STALE_FACTOR - 1) x gap, STALE_SLACK_STEPS)``
        past that: a target seen lately goes stale ``max(STALE_FACTOR x gap,
        gap + STALE_SLACK_STEPS)`` after it was seen, one the plan reaches only
        after a long transient that much after its first planned visit. Each
        target answers for its own gap: the busiest target, planned every few
        steps, is missed within a minute even while a quiet one's gap is long
        (a check held back until the longest gap had passed since the plan
        left the busiest target unobserved 160 s after a healed cut). 16
        vehicles on 8 targets plan gaps of about 6 s, which real flight
        (epochs, uploads) overruns by ``STALE_SLACK_STEPS`` at random.
        A target some vehicle holds a commitment to is not stale until that visit
        is itself that late, or ``HELD_LATE_STEPS`` late: after a plan, a vehicle
        may take off, climb to its layer and fly a minute to its slot, and 16
        vehicles re-planned every 36 s while their first legs were flown, which
        sent them on new first legs.
        """
        if self.plan is None or not self._gaps:
            return

        def late(gap: float) -> float:
            return max((STALE_FACTOR - 1.0) * gap, STALE_SLACK_STEPS)

        held = self._held_visits()
        for k, gap in self._gaps.items():
            if k >= len(last_obs):
                continue
            due = max(last_obs[k] + gap, self._first.get(k, self._installed_at + gap))
            if now - due > late(gap):
                if k in held and now <= held[k] + max(gap + late(gap), HELD_LATE_STEPS):
                    continue  # a vehicle holds it, on a long leg to it: the plan serves it, if late
                self.plan_key = None  # the next aligned epoch rebuilds it
                self.stale_plans += 1
                self.stale_reason = (k, now - last_obs[k], gap, held.get(k))
                self._take_up(k, now, last_obs)
                return

    def _eta(self, vid: int, k: int, now: int) -> int:
        """The step at which ``vid`` could complete a visit of ``k``, from what every member knows alike of it."""
        view = self._views.get(vid)
        if vid == self.vehicle and self._situation is not None and (view is None or self._situation.committed):
            view = self._situation
        start = self._start(vid, now, view)
        return start.ready + self._leg(start, k) + self.problem.t_obs

    def _take_up(self, k: int, now: int, last_obs: Sequence[int]) -> None:
        """A stale target: the member that can observe it soonest flies there first, whatever the plans say.

        Re-planning cures plans built from different knowledge only if the new
        ones agree; until then a target every plan leaves to another vehicle
        stays unobserved (a healed cut left the busiest target unobserved for
        three minutes while every vehicle re-planned). So, besides the re-plan,
        the member with the earliest completion (its committed visit first,
        then the leg; the lower id on a tie) takes it at once. Every vehicle
        computes the same choice from the same starts; if two choose
        themselves, the ordinary claim rules leave the target to one. A vehicle
        back from missed epochs (frozen, stalled) takes nothing up for
        ``RESUME_QUIET_EPOCHS``: its stale view may only be news still queued
        (a vehicle thawed after 15 s saw the busiest target stale and flew to
        it, though a peer had just observed it).
        """
        if self._epoch < self._quiet_until:
            return  # back from missed epochs: what looks stale may only be news not processed yet
        pool = sorted({self.vehicle} | {v for v in self._pool if v in self.problem.homes})
        best = min(pool, key=lambda v: (self._eta(v, k, now), v))
        if best != self.vehicle or (self._rescue is not None and self._rescue[0] == k):
            return
        self._rescue = (k, last_obs[k])
        self.rescues += 1
        self.rescue_of = (k, now - last_obs[k])

    def _rescuing(self, now: int, situation: VehicleSituation) -> tuple[int, int, int] | None:
        """My next visit if I fly to a stale target first (until it is observed, by anyone): (position, target, done)."""
        if self._rescue is None:
            return None
        k, seen = self._rescue
        if k < len(self._obs) and self._obs[k] > seen:  # observed since: nothing left to rescue
            self._rescue = None
            return None
        if situation.committed is not None:
            return None  # my commitment first (my completion time counted it)
        return (self._pos if self._pos is not None else 0), k, now + self._travel(situation, k) + self.problem.t_obs

    def _held_visits(self) -> dict[int, int]:
        """Targets some vehicle holds a commitment to (mine or one announced), and when that visit completes."""
        held: dict[int, int] = {}
        mine = self._situation.committed if self._situation is not None else None
        visits = [mine] if mine is not None else []
        visits += [it.visits[0] for vid, it in self.known.items() if vid != self.vehicle and it.committed and it.visits]
        for v in visits:
            held[v.target] = max(held.get(v.target, v.done), v.done)
        return held

    # ---------------------------------------------------------------- the exchange

    def begin(self, *, epoch: int, now: int, situation: VehicleSituation, previous: Itinerary | None,
              last_obs: Sequence[int], alive: frozenset[int] | None = None,
              peers: Mapping[int, VehicleSituation] | None = None,
              members: frozenset[int] | None = None) -> Action:
        """Announce my committed visit and my next scheduled one for ``epoch`` at step ``now``.

        ``peers``: what this vehicle knows of each peer's situation (position,
        committed visit, target it sits on), the starts of a new plan.
        ``members``: the peers the plan is for (default ``alive``). The daemon
        keeps a peer whose link dropped a moment ago among them, so that a
        lossy link flapping does not re-plan the fleet each time; ``alive``
        (who is in sight now) still decides whom a rejoin waits for.
        """
        if situation.vehicle != self.vehicle:
            raise PlanningError(f"situation of vehicle {situation.vehicle} given to negotiator {self.vehicle}")
        self.state = State.AWAIT_PROPOSALS
        if 0 <= self._epoch < epoch - 1:  # I missed epochs (frozen, stalled): hear what queued up before a rescue
            self._quiet_until = epoch + RESUME_QUIET_EPOCHS
        self._epoch, self._now, self._situation = epoch, now, situation
        in_sight = alive if alive is not None else frozenset(self.problem.homes)
        self._views = peers or {}
        self._pool = frozenset(in_sight | (members or frozenset()))
        self._settle_claims(situation)
        self._note_members(frozenset(in_sight))
        self._see_obs(last_obs)
        self._check_plan(now, last_obs)
        self._refresh_plan(epoch, now, situation, in_sight | (members or frozenset()), peers or {}, last_obs)
        self._next = self._rescuing(now, situation) or self._upcoming(now, situation)
        visits: list[Visit] = [situation.committed] if situation.committed is not None else []
        taking = False
        if self._next is not None:
            _, k, done = self._next
            travel = self._travel(situation, k)
            if situation.committed is None and now >= done - self.problem.t_obs - travel:  # due: claim it now
                visits.append(Visit(target=k, arrive=now + travel, done=now + travel + self.problem.t_obs))
                taking = True
            else:
                visits.append(Visit(target=k, arrive=done - self.problem.t_obs, done=done))
        mine = Itinerary(vehicle=self.vehicle, visits=tuple(visits), committed=situation.committed is not None)
        return Send(Proposal(vehicle=self.vehicle, epoch=epoch, round=1, itinerary=mine, taking=taking,
                             plan=self.plan_digest))

    def _leg(self, start: Start, k: int) -> int:
        """Steps from ``start`` to target ``k`` (0 if it sits on it)."""
        if start.at == k:
            return 0
        return self.problem.leg_steps[start.at][k] if start.at is not None else start.steps_to[k]

    def _travel(self, situation: VehicleSituation, k: int) -> int:
        return self._leg(self._start(self.vehicle, self._now, situation), k)

    def _upcoming(self, now: int, situation: VehicleSituation) -> tuple[int, int, int] | None:
        if self.plan is None:
            return None
        start = self._start(self.vehicle, now, situation)
        nxt = next_visit(self.problem, self.plan, start, after=self._pos, slack=self.slack)
        if nxt is not None and self._pos is None and start.at == nxt[1] and self._just_seen(nxt[1], now):
            # joining my slot on the target I sit on, just observed: begin with the one after it instead
            nxt = next_visit(self.problem, self.plan, start, after=nxt[0], slack=self.slack) or nxt
        if nxt is not None and self._pos is not None:
            slot = self.plan.slot(self.vehicle)
            period = slot[0].cycle / len(slot[0].vehicles) if slot else 0
            k = nxt[1]
            soonest = start.ready + self._leg(start, k) + self.problem.t_obs
            if slot is not None and len(slot[0].vehicles) == 1 and nxt[2] > soonest + self.slack:
                # alone on my route, late for its schedule: no peer's spacing to keep, so fly on now rather
                # than wait out most of a cycle for the next scheduled time (the route's targets gain nothing)
                nxt = (nxt[0], k, soonest)
            elif nxt[2] - soonest > period:  # would wait over a slot period: rejoin
                nxt = next_visit(self.problem, self.plan, start, after=None, slack=self.slack)
        return nxt

    def _just_seen(self, k: int, now: int) -> bool:
        """Target ``k`` was observed less than half a slot period ago (by anyone)."""
        return k < len(self._obs) and now - self._obs[k] < self._separation()

    def _heard(self, received: Iterable[Proposal]) -> set[int]:
        heard: set[int] = set()
        for prop in received:
            if prop.vehicle == self.vehicle:
                continue
            if prop.epoch == self._epoch:
                heard.add(prop.vehicle)
            stamp = (prop.epoch, prop.round)
            if stamp >= self._stamps.get(prop.vehicle, (-1, -1)):
                self._stamps[prop.vehicle] = stamp
                self.known[prop.vehicle] = prop.itinerary
                self._taking[prop.vehicle] = prop.epoch if prop.taking else -1
        return heard

    def _separation(self) -> int:
        slot = self.plan.slot(self.vehicle) if self.plan is not None else None
        period = slot[0].cycle / len(slot[0].vehicles) if slot else 0
        return max(self.problem.t_obs + 1, int(period // 2))

    def _beaten(self, target: int, done: int, *, planned: bool = True) -> tuple[int, str] | None:
        """Does a peer hold a better claim than mine (taking it now, completing at ``done``) on ``target``?

        A peer's held commitment always wins (whatever its ETA: it may be
        running late); a peer taking the same target this epoch wins by the
        earlier completion, then the lower id (both sides apply the same order
        to the same two claims, so exactly one takes it); a peer's planned visit
        wins when it completes within half a slot period of mine and earlier
        (not against ``planned=False``: a stale target's rescue, which no plan
        served). Returns the peer that wins and why ("held", "taking",
        "planned"), else None.
        """
        sep = self._separation()
        mine = (done, self.vehicle)
        for vid, it in self.known.items():
            for i, v in enumerate(it.visits):
                if v.target != target:
                    continue
                if i == 0 and it.committed:  # held: flying to it or observing it, never two at once
                    return vid, "held"
                if i == 0 and self._taking.get(vid) == self._epoch:
                    if (v.done, vid) < mine:
                        return vid, "taking"
                elif planned and abs(v.done - done) < sep and (v.done, vid) < mine:
                    return vid, "planned"
        return None

    def _held_first_by(self, mine: Visit, heard: set[int]) -> int | None:
        """A peer heard this epoch that holds my committed target too and completes it first (then: lower id).

        Only a partition (or a late link) can let two vehicles hold one target:
        each half took it while the other was out of hearing. Once both hear
        each other's proposal of the same epoch, both order the two the same
        way and exactly one releases it.
        """
        for vid in sorted(heard):
            it = self.known.get(vid)
            if it is None or not it.committed or not it.visits or it.visits[0].target != mine.target:
                continue
            if (it.visits[0].done, vid) < (mine.done, self.vehicle):
                return vid
        return None

    def on_proposals(self, received: Iterable[Proposal], *, alive: frozenset[int] | None = None) -> Action:
        """Decide the epoch from the peers' announcements heard (missing ones: their last known)."""
        if self.state is not State.AWAIT_PROPOSALS:
            raise PlanningError(f"negotiator of vehicle {self.vehicle}: event 'proposals' is illegal in state {self.state.value!r}")
        self.state = State.IDLE
        received = list(received)
        heard = self._heard(received)
        self._note_digests(received)
        assert self._situation is not None
        self._settle_claims(self._situation)  # late proposals of past epochs included
        expected = (alive if alive is not None else frozenset(self.known)) - {self.vehicle}
        complete = expected <= heard
        sit = self._situation
        assert sit is not None
        if sit.committed is not None and self._held_first_by(sit.committed, heard) is not None:
            self.released += 1  # two of us fly to one target (a cut healed): the later one lets it go
            self._collisions += 1
            return Done(Outcome(itinerary=Itinerary(vehicle=self.vehicle), complete=complete, replans=0, collisions=1))
        if sit.committed is not None or self._next is None:
            kept = Itinerary(vehicle=self.vehicle, visits=(sit.committed,) if sit.committed else (),
                             committed=sit.committed is not None)
            return Done(Outcome(itinerary=kept, complete=complete, replans=0, collisions=0))
        j, k, done = self._next
        pb = self.problem
        travel = self._travel(sit, k)
        early = self._now < done - pb.t_obs - travel  # early for my slot: hold here
        if not early and self._unheard_rejoiner() is not None:  # due, but a peer's claims are unknown: hold
            self.rejoin_waits += 1
            early = True
        if early:
            wait = Itinerary(vehicle=self.vehicle, visits=(Visit(target=k, arrive=done - pb.t_obs, done=done),))
            return Done(Outcome(itinerary=wait, complete=complete, replans=0, collisions=0, waiting=True))
        arrive = self._now + travel
        rescue = self._rescue is not None and self._rescue[0] == k
        beaten = self._beaten(k, arrive + pb.t_obs, planned=not rescue)
        if rescue:  # taken, or another holds or takes it now: either way it is served; then my slot, joined anew
            self._rescue, j = None, self._pos
        if beaten is not None:
            self.last_yield = (k, *beaten)
            self._collisions += 1
            self._pos, self._next = j, None  # yield: the next position of my route at the next epoch
            return Done(Outcome(itinerary=Itinerary(vehicle=self.vehicle), complete=complete, replans=0, collisions=1))
        self._pos, self._next = (None if rescue else j), None
        taken = Itinerary(vehicle=self.vehicle, visits=(Visit(target=k, arrive=arrive, done=arrive + pb.t_obs),),
                          committed=True)
        return Done(Outcome(itinerary=taken, complete=complete, replans=0, collisions=0))

    def on_plan(self, itinerary: Itinerary) -> Action:
        raise PlanningError(f"negotiator of vehicle {self.vehicle}: the patrol negotiator never asks for a plan")
