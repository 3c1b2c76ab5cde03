"""The vehicle agent: beliefs, intentions and scheduler wired to Zenoh, MAVLink and the state dir.

Theory of operation. Everything that happens reaches the agent as a
*perception* on one queue: autopilot telemetry, the decision-epoch clock, peer
messages, GCS missions and commands (verified first; the handlers are in
``agentd.daemon.inbound``). The Reactive loop takes
them one by one, runs belief revision (``beliefs.revise``, the lookup table)
and hands every event that calls for a reaction to the scheduler, which walks
the verified intention network (Reactive → Safe-Path / Planning → Broker).
Peer proposals also go straight to the negotiation inbox, so a negotiation in
progress never waits behind the queue. The only things the agent does to the
world are: publish (proposals, observations, state), answer queries
(status, mission), fly (the flight director) and write its state dir.
"""

from __future__ import annotations

import asyncio
import logging
import math
import random
import time
from typing import Any, Awaitable, Callable

from agentd import wire
from agentd.autopilot import MAV_CMD_NAV_WAYPOINT, Autopilot
from agentd.clock import FleetClock
from agentd.daemon.beliefs import Beliefs, install_mission, revise
from agentd.daemon.catchup import Catchup
from agentd.daemon.collector import Collector
from agentd.daemon.config import DaemonConfig
from agentd.daemon import heap
from agentd.daemon.flight import FlightDirector, safe_path
from agentd.daemon.inbound import Inbound
from agentd.daemon.links import LinkMonitor
from agentd.daemon.intentions import Broker, Planning, Reactive, SafePath
from agentd.daemon.library import Library
from agentd.daemon.negotiation import Inbox, NegotiationDriver, epoch_of, percentiles, to_wire
from agentd.daemon.perceptions import EpochTick, EventKind, ItemReached, MissionAccepted, NewNoFlyZone, NewThreat, Perception
from agentd.daemon.scheduler import Reaction, Scheduler
from agentd.daemon.view import IntentionCounter
from agentd.daemon.zones import ZoneCommands
from agentd.errors import MissionError
from agentd.model.mission import Mission, NegotiationKind
from agentd.model.template import mission_to_dict, parse_mission
from agentd.negotiation import Negotiator, Outcome, Proposal, make_negotiator
from agentd.planning.itinerary import Itinerary, VehicleSituation, Visit
from agentd.security import LinkKeys, ReplayGuard, SigningKey, Verifier, identity_problem
from agentd.store import StateStore
from agentd.timing import TimingMonitor
from agentd.timing.network import IntentionNetwork
from agentd.transport.base import Transport
from agentd.transport.keys import Keys

log = logging.getLogger("agentd.agent")

LOOP_RESTART_S = 0.5  # pause before a crashed loop restarts (no hot spin on a persistent fault)
LEAVING_MODES = ("RTL", "LAND", "LANDED", "AUTO.RTL", "AUTO.LAND", "QLAND")  # a peer flying these is leaving the patrol
SILENT_NO_FUEL_S = 600.0  # without a fuel model, a silent peer is presumed down after this long (mission s)
FLIGHT_MARGIN_STEPS = 1  # per visit, beyond a departure epoch: upload, acceleration, turn (patrol schedule)
PLAN_ALIGN_EPOCHS = 2  # patrol plans are rebuilt on even epochs, so peers noticing a change apart rebuild alike
PRESENCE_EPOCHS = 4  # identity on: a peer silent (no verified message) this many epochs or state periods is gone
PATROL_WAIT_SHARE = 0.75  # of the Planning budget, the longest the patrol exchange waits for the peers' proposals
GC_SKIP_MAX = 3  # epochs the garbage collection may wait for a reaction still running at mid-epoch
REACTING = {EventKind.THREAT, EventKind.NO_FLY_ZONE, EventKind.FUEL_LEVEL, EventKind.COMMAND, EventKind.EPOCH}


def _leaving(state: wire.VehicleState | None) -> bool:
    """A peer's last state says it is leaving the patrol: its autopilot returns or lands, or it flies home."""
    return state is not None and (state.home_bound or state.mode.upper() in LEAVING_MODES)


class Agent(Inbound, Catchup):
    """One vehicle's BDI agent; ``run()`` until ``stop()``."""

    def __init__(self, config: DaemonConfig, *, transport: Transport, autopilot: Autopilot, store: StateStore,
                 clock: FleetClock, network: IntentionNetwork, verifier: Verifier,
                 vehicle_key: SigningKey | None = None) -> None:
        self.config = config
        self.vid = config.vehicle_id
        self.transport = transport
        self.autopilot = autopilot
        self.store = store
        self.clock = clock
        self.verifier = verifier
        self.vehicle_key = vehicle_key  # signs what we publish when the mission lists vehicle keys
        self.replay_guard = ReplayGuard()
        # pair keys with each peer (a tag each checks in ~10 us instead of our signature in ~150): with a vehicle key
        self.link_keys = LinkKeys(self.vid, config.fleet) if vehicle_key is not None else None
        self.keys = Keys(config.fleet)
        self.beliefs = Beliefs(vehicle=self.vid)
        self.library = Library()
        self.inbox = Inbox()
        self.monitor = TimingMonitor(network)
        self.collector = Collector()
        self.scheduler = Scheduler(network, {"Reactive": Reactive(self), "SafePath": SafePath(self),
                                             "Planning": Planning(self), "Broker": Broker(self)}, self.monitor)
        self.negotiator: Negotiator | None = None
        self.driver = NegotiationDriver(self.vid, None, self.inbox, self._publish_proposal,  # type: ignore[arg-type]
                                        round_timeout=config.round_timeout_s or 0.2, plan_cut=config.plan_cut_s,
                                        slowdown_s=config.planner_slowdown_s)
        self.flight = FlightDirector(autopilot, clock, altitude_m=0.0, speed_mps=1.0, on_observed=self._observed)
        self.links = LinkMonitor(clock.speedup)  # per-peer delay and round trip, fed by inbound.py
        self.queue: asyncio.Queue[Perception] = asyncio.Queue()
        self.counters: dict[str, int] = {"dropped_messages": 0, "rejected_gcs": 0, "revision_mismatch": 0,
                                         "observations_published": 0, "missions_accepted": 0, "catchup_queries": 0,
                                         "belief_revision_errors": 0, "loop_restarts": 0,
                                         "store_write_errors": 0, "peer_tags_checked": 0,
                                         "peer_signatures_checked": 0}
        self.counters.update({k: v for k, v in store.load_counters().items()
                              if k in self.counters or k.startswith(("dropped_", "rejected_"))})  # by-reason counts
        self._obs_seq = 0
        self._seen_obs: set[tuple[int, int]] = set()
        self.zone_commands = ZoneCommands()  # zone commands (adds, removes) taken for the current mission
        self._stop = asyncio.Event()
        self._tasks: list[asyncio.Task[Any]] = []
        self._decls: list[Any] = []
        self._telemetry_at = 0.0
        self._mission_envelope: bytes | None = None
        self._mission_issued_at: float | None = None  # when the GCS signed the mission (None: from a file)
        self._last_catchup: dict[str, float] = {}
        self._published: wire.VehicleState | None = None  # my last published state
        self._negotiated_from: Visit | None = None  # the committed visit the running epoch began with

    # ---------------------------------------------------------------- lifecycle

    async def start(self) -> None:
        """Recover durable state, subscribe, declare presence, start the loops."""
        guard = self.store.load_replay_guard()
        if guard:
            self.verifier.import_guard(guard)
        stored = self.store.load_mission()
        if stored is not None:
            try:
                self._accept(stored.revision, parse_mission(stored.mission, source="state-dir mission"))
                self._mission_envelope = stored.envelope
                self._mission_issued_at = self._mission_signed_at(stored.envelope)
            except MissionError as e:
                log.error("store.mission_unreadable error=%s", e)
        if self.config.mission is not None and (self.beliefs.mission is None or self.config.mission.revision > self.beliefs.revision):
            self._accept(self.config.mission.revision, self.config.mission)
            self._mission_envelope = self._mission_issued_at = None
            self.store.save_mission(self.config.mission.revision, mission_to_dict(self.config.mission))
        if self.beliefs.mission is not None:
            self._resume_constraints(self.store.load_constraints(self.beliefs.revision))
            if self.zone_commands:
                log.info("store.resumed constraints=%d", len(self.zone_commands))
        observations = self.store.load_observations()
        if self.beliefs.mission is not None and observations:
            # Resume the idleness picture: the mission began no later than the first logged observation.
            b = self.beliefs
            first = int(min(o.t for o in observations) // b.mission.step_s)
            b.last_obs = [min(v, first) for v in b.last_obs]
            b.idle_since = min(b.idle_since, first)
            for obs in observations:
                b.observe(obs.target, obs.t)
                self._seen_obs.add((obs.vehicle, obs.seq))
                if obs.vehicle == self.vid:
                    self._obs_seq = max(self._obs_seq, obs.seq + 1)
            log.info("store.resumed observations=%d", len(observations))
        k, t = self.keys, self.transport
        self._decls += [
            t.subscribe(k.proposal(), self._on_proposal),
            t.subscribe(k.obs(), self._on_obs),
            t.subscribe(k.state(), self._on_state),
            t.subscribe(k.mission(), self._on_mission),
            t.subscribe(k.cmd(self.vid), self._on_cmd),
            t.subscribe(k.cmd("all"), self._on_cmd),
            t.queryable(k.status(self.vid), self._on_status_query),
            t.queryable(k.mission(), self._on_mission_query),
            t.queryable(k.constraints(self.vid), self._on_constraints_query),
            t.watch_liveliness(k.alive(), self._on_alive),
            t.liveliness_token(k.alive(self.vid)),
        ]
        self.autopilot.on_telemetry(self._on_telemetry)
        self.autopilot.on_reached(lambda seq: self.queue.put_nowait(ItemReached(seq=seq)))
        if self.beliefs.mission is None:
            await self._recover_mission_from_peers()
        loops = (self._reactive_loop, self._epoch_loop, self._state_loop, self._persist_loop, self._gc_loop)
        self._tasks = [asyncio.create_task(self._supervised(f)) for f in loops]
        self.collector.take_over()  # from here on, cyclic garbage is collected between epochs (collector.py)
        log.info("agent.started vehicle=%d fleet=%s mission=%s revision=%d", self.vid, self.config.fleet,
                 self.beliefs.mission.name if self.beliefs.mission else None, self.beliefs.revision)

    async def run(self) -> None:
        try:
            await self.start()
            await self._stop.wait()
            await self.shutdown()
        finally:
            self.collector.close()  # also when cancelled: the process gets its automatic collector back

    def stop(self) -> None:
        self._stop.set()

    async def shutdown(self) -> None:
        """Leave the vehicle safe (hold or RTL, as configured), save state, close the session."""
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self.flight.cancel()
        if self.autopilot.link_ok:
            if self.config.on_exit == "rtl":
                await self._return_home()
            else:
                await self.flight.hold()
        await self._save_state()
        for d in self._decls:
            d.close()
        self.collector.close()
        log.info("agent.stopped vehicle=%d", self.vid)

    async def _save_state(self) -> None:
        """Counters and replay guard to disk, after every write already handed to the store's thread."""
        await asyncio.gather(self._persist_later("counters", self.store.save_counters, self.all_counters()),
                             self._persist_later("replay guard", self.store.save_replay_guard,
                                                 self.verifier.export_guard()))

    # ---------------------------------------------------------------- loops

    async def _supervised(self, loop_fn: Callable[[], Awaitable[None]]) -> None:
        """Run one of the agent's loops forever: a crash is logged, counted and the loop restarted."""
        name = loop_fn.__name__.strip("_")
        while True:
            try:
                await loop_fn()
                return
            except asyncio.CancelledError:
                raise
            except Exception:  # noqa: BLE001 - the vehicle keeps flying on a bug in one loop
                self.counters["loop_restarts"] += 1
                log.exception("agent.loop_crashed loop=%s (restarting)", name)
                await asyncio.sleep(LOOP_RESTART_S)

    async def _reactive_loop(self) -> None:
        """The Reactive intention's perception pump: belief revision, then reactions."""
        loop = asyncio.get_running_loop()
        while True:
            p = await self.queue.get()
            arrived = loop.time()
            problem = self.beliefs.problem
            try:
                events = revise(self.beliefs, p, self.clock.now())
            except (MissionError, ValueError) as e:
                log.warning("belief_revision.failed perception=%s error=%s", type(p).__name__, e)
                continue
            except Exception:  # noqa: BLE001 - a bug in one rule must not stop the agent perceiving
                log.exception("belief_revision.crashed perception=%s", type(p).__name__)
                self.counters["belief_revision_errors"] += 1
                continue
            if self.beliefs.problem is not problem:  # a mission or a zone: a new Problem was built
                heap.release()
            if isinstance(p, MissionAccepted):
                self._new_mission()
            elif isinstance(p, (NewNoFlyZone, NewThreat)):
                zone = p.zone if isinstance(p, NewNoFlyZone) else p.threat
                log.info("constraint.added kind=%s id=%s", "nfz" if isinstance(p, NewNoFlyZone) else "threat", zone.id)
            for ev in events:
                if ev.kind in REACTING:
                    asyncio.create_task(self.scheduler.react(ev, arrived=arrived))

    async def _epoch_loop(self) -> None:
        """The shared-clock tick: one EpochTick at the start of every decision epoch."""
        while True:
            mission = self.beliefs.mission
            if mission is None:
                await asyncio.sleep(0.1)
                continue
            now = self.clock.now()
            nxt = epoch_of(now, mission.epoch_s) + 1
            await asyncio.sleep(self.clock.wall_delay(nxt * mission.epoch_s - now))
            if self.beliefs.mission is mission:
                self.queue.put_nowait(EpochTick(epoch=nxt))

    def state_period_s(self) -> float:
        """Wall seconds between our states: ``config.state_period_s``, stretched in a large fleet
        (``wire.state_period_s``: every peer's daemon hears all of ours, on one shared radio channel)."""
        mission = self.beliefs.mission
        return wire.state_period_s(len(mission.vehicles) if mission is not None else 1, self.config.state_period_s)

    async def _state_loop(self) -> None:
        while True:
            await asyncio.sleep(self.state_period_s())
            b = self.beliefs
            if b.position is None:
                continue
            it = b.itinerary
            msg = wire.VehicleState(vehicle=self.vid, t=self.clock.now(), position=b.position, alt=b.alt or 0.0,
                                    fuel=b.fuel if b.fuel is not None else 0.0, mode=b.mode,
                                    intention=self.scheduler.active, committed=self._committed_id(it),
                                    epoch=max(b.epoch, 0),  # -1 until the first epoch ticks: the one about to start
                                    revision=b.revision if b.mission is not None else None,
                                    constraints=self.constraints_digest(), echo=self.links.echoes(self.clock.now()),
                                    home_bound=self.flight.home_bound, seen=b.seen(), kx=self._link_public())
            await self.transport.publish(self.keys.state(self.vid), self.encode(msg))
            self._published = msg

    async def _gc_loop(self) -> None:
        """Collect cyclic garbage at the middle of every epoch, when no reaction runs (``collector.py``)."""
        skipped = 0
        while True:
            mission = self.beliefs.mission
            if mission is None:
                await asyncio.sleep(1.0)
            else:
                now = self.clock.now()
                middle = (epoch_of(now, mission.epoch_s) + 0.5) * mission.epoch_s
                await asyncio.sleep(self.clock.wall_delay(middle - now if middle > now else middle + mission.epoch_s - now))
                if self.scheduler.active != "idle" and skipped < GC_SKIP_MAX:
                    skipped += 1  # a reaction overran into the middle of the epoch: not now
                    continue
            skipped = 0
            self.collector.run()

    async def _persist_loop(self) -> None:
        """Every 2 s, counters and replay guard to disk when they changed, on the store's writer thread."""
        saved: tuple[dict[str, int], dict[str, Any]] | None = None
        while True:
            await asyncio.sleep(2.0)
            now = (self.all_counters(), self.verifier.export_guard())
            if now == saved:
                continue
            counters, guard = now
            writes = [self._persist_later("counters", self.store.save_counters, counters)]  # fsync off the loop
            if saved is None or guard != saved[1]:
                writes.append(self._persist_later("replay guard", self.store.save_replay_guard, guard))
            await asyncio.gather(*writes)
            saved = now

    # ---------------------------------------------------------------- what intentions use (view.IntentionView)

    def _accept(self, revision: int, mission: Mission) -> None:
        if self.vid not in {v.id for v in mission.vehicles}:
            raise MissionError(f"vehicle {self.vid} is not in the mission's vehicles list", source=mission.name,
                               path="vehicles")
        problem = identity_problem(mission.vehicle_keys(), self.vid, self.vehicle_key)
        if problem is not None:
            raise MissionError(problem, source=mission.name, path="vehicles")
        install_mission(self.beliefs, revision, mission, self.clock.now())
        self._new_mission()
        heap.release()  # what building the Problem freed (agentd.daemon.heap)

    def _new_mission(self) -> None:
        b = self.beliefs
        assert b.mission is not None  # zones added in flight belonged to the previous mission
        self.zone_commands.reset({("nfz", z.id) for z in b.mission.no_fly_zones}
                                 | {("threat", z.id) for z in b.mission.threats})
        assert b.mission is not None and b.problem is not None
        self.counters["missions_accepted"] += 1
        rng = random.Random(f"{self.config.seed}/{self.vid}/{b.revision}")
        self.negotiator = make_negotiator(b.mission.negotiation.kind, b.problem, self.vid, rng=rng,
                                          max_expansions=self.config.max_expansions, align=PLAN_ALIGN_EPOCHS,
                                          margin=b.problem.epoch_steps + FLIGHT_MARGIN_STEPS,
                                          lag=b.problem.epoch_steps, defer_plans=True)
        self.driver.negotiator = self.negotiator
        # identity on: presence needs verified word (a token is unsigned); a few epochs, and never fewer state periods
        b.presence_s = (PRESENCE_EPOCHS * max(b.mission.epoch_s, self.state_period_s() * self.clock.speedup)
                        if b.mission.vehicle_keys() else None)
        # DSA waits at most the mission's round timeout per round; the patrol exchange waits up to
        # PATROL_WAIT_SHARE of the Planning budget (the verified bound on how long a reaction may take), so a slow
        # link delays it, never stalls it, and the rest is head-room for the decision on a loaded machine (waiting
        # to the deadline overran the budget by the loop's lag: 16 daemons on 2 cores, 49 overruns in 30 s)
        dsa = b.mission.negotiation.kind is NegotiationKind.DSA
        patrol_wait = PATROL_WAIT_SHARE * self.scheduler.network.budget_s("Planning")
        self.driver.round_timeout = self.config.round_timeout_s or (b.mission.dsa.round_timeout_s if dsa else patrol_wait)
        self.autopilot.origin = b.mission.origin
        self.flight.altitude_m = b.mission.altitude_of(self.vid)  # its own layer: no two aircraft at one altitude
        self.flight.speed_mps = b.mission.v0
        self.autopilot.fuel_capacity = b.mission.fuel.capacity
        log.info("mission.accepted name=%s revision=%d targets=%d negotiator=%s", b.mission.name, b.revision,
                 b.problem.n, b.mission.negotiation.kind.value)
        epoch_wall = b.mission.epoch_s / self.clock.speedup
        planning = self.scheduler.network.budget_s("Planning")
        if epoch_wall < planning:
            log.warning("timing.epoch_shorter_than_planning epoch_wall_s=%.3f planning_budget_s=%.3f "
                        "(reactions may queue when links are slow)", epoch_wall, planning)

    def can_plan(self) -> bool:
        b = self.beliefs
        return b.ready and self.negotiator is not None and not (b.recalled or b.low_fuel or b.holding)

    def now_step(self) -> int:
        assert self.beliefs.mission is not None
        return int(self.clock.now() // self.beliefs.mission.step_s)

    def _committed_id(self, it: Itinerary | None) -> str | None:
        if it is None or not it.committed or not it.visits or self.beliefs.problem is None:
            return None
        return self.beliefs.problem.ids[it.visits[0].target]

    def empty_itinerary(self) -> Itinerary:
        return Itinerary(vehicle=self.vid)

    def situation(self) -> VehicleSituation:
        b = self.beliefs
        assert b.position is not None and b.problem is not None and b.geometry is not None
        it = b.itinerary
        committed = it.visits[0] if it is not None and it.committed and it.visits else None
        at = None
        for k, p in enumerate(b.problem.positions):
            if abs(p[0] - b.position[0]) < 1.0 and abs(p[1] - b.position[1]) < 1.0:
                at = k
        position = b.geometry.nearest_free(b.position)
        return VehicleSituation(vehicle=self.vid, position=position, fuel=b.fuel if b.fuel is not None else b.mission.fuel.capacity,  # type: ignore[union-attr]
                                committed=committed, at_target=at)

    def peer_proposals(self) -> list[Proposal]:
        return list(self.inbox.latest.values())

    def valid(self, it: Itinerary) -> bool:
        """The itinerary still satisfies the zone constraints: every target it visits lies in free space (no fuel check)."""
        b = self.beliefs
        if b.geometry is None or b.problem is None:
            return False
        for v in it.visits:
            if not b.geometry.is_free(b.problem.positions[v.target]):
                return False
        return True

    def itinerary_violated(self) -> bool:
        """Does the leg being flown now cross a no-fly zone or a threat?"""
        leg = self.flight.leg
        b = self.beliefs
        if leg is None or b.geometry is None:
            return False
        return b.geometry.violates(leg.path) or b.geometry.exposure(leg.path) > 0

    async def reroute_committed(self) -> bool:
        """Fly the committed target along a path that respects the new constraints, if one exists."""
        b = self.beliefs
        it = b.itinerary
        if it is None or not it.committed or not it.visits or b.position is None or b.geometry is None:
            return True  # nothing committed: nothing to make safe
        target = b.problem.positions[it.visits[0].target]  # type: ignore[union-attr]
        if not b.geometry.is_free(target):
            return False
        path = safe_path(b.geometry, b.position, target)
        if path is None or b.geometry.violates(path):
            return False
        await self.flight.fly_to(b.problem.ids[it.visits[0].target], path, b.mission.t_obs, b.mission.origin)  # type: ignore[union-attr]
        return True

    def release_commitment(self) -> None:
        b = self.beliefs
        if b.itinerary is not None and b.itinerary.committed:
            self._set_itinerary(Itinerary(vehicle=self.vid, visits=b.itinerary.visits[1:]))
            self.flight.leg = None

    def adopt_tail(self, picked: Itinerary) -> None:
        """Make ``picked`` the starting proposal of the next epoch, keeping the committed visit."""
        b = self.beliefs
        current = b.itinerary
        if current is not None and current.committed and current.visits:
            head = current.visits[0]
            tail = tuple(v for v in picked.visits if v.target != head.target)
            self._set_itinerary(Itinerary(vehicle=self.vid, visits=(head,) + tail, committed=True))
        else:
            self._set_itinerary(Itinerary(vehicle=self.vid, visits=picked.visits))

    def keep_commitment_only(self) -> Itinerary:
        it = self.beliefs.itinerary
        if it is not None and it.committed and it.visits:
            return Itinerary(vehicle=self.vid, visits=it.visits[:1], committed=True)
        return self.empty_itinerary()

    async def negotiate(self, reaction: Reaction, deadline: float) -> Outcome:
        b = self.beliefs
        assert b.problem is not None and b.mission is not None
        situation = self.situation()
        self._negotiated_from = situation.committed  # what the epoch may keep (see ``enable``)
        return await self.driver.negotiate(
            epoch=b.epoch, now=self.now_step(), situation=situation, previous=b.itinerary,
            last_obs=list(b.last_obs), unobserved=b.idle_since, alive=self.patrolling_peers(),
            members=self.plan_members(),
            problem=b.problem, goal=b.goal, library=self.library,
            deadline=deadline - self.config.margin_s, valid=self.valid, peers=self.peer_situations(),
            gone=self.gone_peers(), scheduled_at=self._epoch_began_at(b.epoch, b.mission.epoch_s),
            dequeued_at=reaction.started)

    def _epoch_began_at(self, epoch: int, epoch_s: float) -> float:
        """``time.monotonic()`` when ``epoch`` began on the shared clock (for the epoch trace only)."""
        return time.monotonic() - (self.clock.now() - epoch * epoch_s) / self.clock.speedup

    def patrolling_peers(self, *, grace: float = 0.0) -> frozenset[int]:
        """Live peers still on the job: not seen returning home or landing (those leave the patrol's members).

        ``grace`` (mission s): also those present until that long ago (the plan's members; see ``member_grace_s``).
        """
        b = self.beliefs
        return frozenset(v for v in b.alive_peers(self.clock.now(), grace=grace) if not _leaving(b.peers[v].state))

    def plan_members(self) -> frozenset[int]:
        """The peers the patrol plan is for: patrolling, or out of sight for less than ``member_grace_s`` (wall)."""
        return self.patrolling_peers(grace=self.config.member_grace_s * self.clock.speedup)

    def gone_peers(self) -> frozenset[int]:
        """Silent peers known to be out of the way: last seen returning home or landing, or silent beyond their fuel.

        Until then a silent peer is taken to be where it was, still on its
        committed target (physical deconfliction: nobody flies into it).
        """
        b = self.beliefs
        if b.mission is None:
            return frozenset()
        now, burn, v0 = self.clock.now(), b.mission.fuel.burn_per_m, b.mission.v0
        present = b.alive_peers(now)  # with identity on, a token without verified word is no presence
        out = set()
        for vid, peer in b.peers.items():
            st = peer.state
            if vid in present or vid == self.vid or st is None:
                continue
            endurance = st.fuel / (burn * v0) if burn > 0 else SILENT_NO_FUEL_S
            if _leaving(st) or now - st.t > endurance:
                out.add(vid)
        return frozenset(out)

    def peer_situations(self) -> dict[int, VehicleSituation]:
        """What the peers' last states and proposals say of them: where they are, what they are committed to."""
        b = self.beliefs
        if b.problem is None:
            return {}
        out = {}
        states = {vid: peer.state for vid, peer in b.peers.items() if peer.state is not None}
        if self._published is not None:  # myself as my peers know me, so that we all plan from the same starts
            states[self.vid] = self._published
        for vid, state in states.items():
            pos = state.position
            at = next((k for k, p in enumerate(b.problem.positions)
                       if abs(p[0] - pos[0]) < 1.0 and abs(p[1] - pos[1]) < 1.0), None)
            out[vid] = VehicleSituation(vehicle=vid, position=pos, fuel=state.fuel, at_target=at)
        return out

    def _set_itinerary(self, it: Itinerary | None) -> None:
        """Change the agreed itinerary, logging every change of commitment (tests and audits read them)."""
        b = self.beliefs
        before, after = self._committed_id(b.itinerary), self._committed_id(it)
        b.itinerary = it
        if before != after:
            t = self.clock.now()
            if before is not None:
                log.info("commitment.end target=%s t=%.3f", before, t)
            if after is not None:
                log.info("commitment.start target=%s t=%.3f", after, t)

    async def abstain(self) -> None:
        """Take part in this epoch without claiming anything (recalled, low on fuel, holding, not ready)."""
        b = self.beliefs
        if b.problem is None or b.mission is None or self.negotiator is None:
            return
        empty = self.keep_commitment_only() if not (b.recalled or b.low_fuel) else self.empty_itinerary()
        for rnd in range(1, self.negotiator.exchanges + 1):
            await self._publish_proposal(Proposal(vehicle=self.vid, epoch=b.epoch, round=rnd, itinerary=empty))

    async def enable(self, it: Itinerary) -> None:
        """Adopt the agreed itinerary and fly its committed visit (or stop where it is, if the epoch released it).

        An epoch decides from the situation at its start: a commitment it kept
        may have been observed, and so ended, while the proposals were awaited
        (a long wait on a slow link). That visit is done; adopting it again
        started it anew, and a vehicle re-observed the target it sat on epoch
        after epoch (at 100 ms one way, three times in a row, missing its
        slots: a 181 s gap on its route).
        """
        b = self.beliefs
        kept, self._negotiated_from = self._negotiated_from, None
        if it.committed and it.visits and kept is not None and it.visits[0] == kept:
            current = b.itinerary
            if current is None or not current.committed or not current.visits or current.visits[0] != kept:
                it = Itinerary(vehicle=self.vid, visits=it.visits[1:])
        was = self._committed_id(b.itinerary)
        self._set_itinerary(it)
        if was is not None and not it.committed and self.flight.leg is not None and self.flight.observing is None:
            # the negotiation let the commitment go (a peer holds the same target and completes first): hold here
            log.info("commitment.released target=%s", was)
            self.flight.leg = None
            await self.flight.hold()
            return
        if not it.committed or not it.visits or b.position is None or b.geometry is None or b.mission is None:
            return
        target_id = b.problem.ids[it.visits[0].target]  # type: ignore[union-attr]
        target = b.problem.positions[it.visits[0].target]  # type: ignore[union-attr]
        if self.flight.leg is not None and self.flight.leg.target == target_id:
            return
        path = safe_path(b.geometry, b.position, target)
        if path is None:
            self.release_commitment()
            return
        asyncio.create_task(self.flight.fly_to(target_id, path, b.mission.t_obs, b.mission.origin))

    def count(self, name: IntentionCounter, n: int = 1) -> None:
        """An intention's count (planner calls and cuts, cut negotiations), kept with the negotiation's."""
        self.driver.counters[name] += n

    async def hold(self) -> None:
        await self.flight.hold()

    async def go_home(self, why: str) -> None:
        log.warning("vehicle.returning_home reason=%s", why)
        self._set_itinerary(self.empty_itinerary())
        await self._return_home()

    async def _return_home(self) -> None:
        """Home around the no-fly zones (the mission's, and those added in flight) when the way is known."""
        b = self.beliefs
        path = None
        if b.geometry is not None and b.position is not None and b.mission is not None:
            path = safe_path(b.geometry, b.position, b.mission.home(self.vid))
        await self.flight.return_home(path, b.mission.origin if b.mission is not None else None)

    def _observed(self, target: str, t: float) -> None:
        """Our own observation completed: believe it, persist it, tell the fleet, free the commitment."""
        b = self.beliefs
        b.observe(target, t)
        obs = wire.Observation(vehicle=self.vid, target=target, t=t, seq=self._obs_seq)
        self._obs_seq += 1
        written = self._persist_later("observation", self.store.append_observation, obs)
        it = b.itinerary
        if it is not None and it.committed and it.visits and b.problem is not None and b.problem.ids[it.visits[0].target] == target:
            self._set_itinerary(Itinerary(vehicle=self.vid, visits=it.visits[1:]))
        self.counters["observations_published"] += 1
        asyncio.get_running_loop().create_task(self._announce(obs, written))
        log.info("observation.completed target=%s t=%.1f", target, t)

    async def _announce(self, obs: wire.Observation, written: asyncio.Future[bool]) -> None:
        """Publish our observation once it is on disk (or its write failed: the fleet must still hear it)."""
        await written
        await self.transport.publish(self.keys.obs(self.vid), self.encode(obs))

    async def _publish_proposal(self, p: Proposal) -> None:
        b = self.beliefs
        assert b.problem is not None and b.mission is not None
        msg = to_wire(p, b.problem, b.mission, b.revision, self.clock.now())
        await self.transport.publish(self.keys.proposal(self.vid), self.encode(msg))

    # ---------------------------------------------------------------- queries

    def all_counters(self) -> dict[str, int]:
        out = dict(self.counters)
        out.update(self.driver.counters)
        out.update({f"flight_{k}": v for k, v in self.flight.counters.items()})
        out.update(self.scheduler.counters)
        # runs over their budget: the daemon's own overruns, and the ones only the host's run queue explains
        out["assumption_violated"] = self.monitor.violations
        out["host_preempted"] = self.monitor.host_preempted
        out["stale_plans"] = getattr(self.negotiator, "stale_plans", 0)
        out["seen_caught_up"], out["seen_refused"] = self.beliefs.seen_caught_up, self.beliefs.seen_refused
        for name in ("rejoin_waits", "disagreements", "disagreement_replans", "released", "rescues"):
            out[name] = getattr(self.negotiator, name, 0)
        out.update({f"verifier_{k}": v for k, v in getattr(self.verifier, "counters", {}).items()})
        return out

    def _last_observed(self) -> dict[str, float | None]:
        """Per target id, the mission time of its last observation this vehicle knows of (None: none since it began)."""
        b = self.beliefs
        if b.problem is None or b.mission is None:
            return {}
        step = b.mission.step_s
        return {tid: s * step if s else None for tid, s in zip(b.problem.ids, b.seen())}

    def status(self) -> dict[str, Any]:
        b = self.beliefs
        it = b.itinerary
        ids = b.problem.ids if b.problem is not None else ()
        leg = self.flight.leg
        return {
            "vehicle": self.vid,
            "t": self.clock.now(),
            "mission": b.mission.name if b.mission else None,
            "revision": b.revision,
            "constraints": self.constraint_ids(),
            "position": list(b.position) if b.position else None,
            "alt": b.alt,
            "fuel": b.fuel,
            "mode": b.mode,
            "active_intention": self.scheduler.active,
            "epoch": b.epoch,
            "committed": self._committed_id(it),
            "itinerary": [[ids[v.target], v.done * (b.mission.step_s if b.mission else 1.0)] for v in (it.visits if it else ())],
            "mavlink_mission": [[i.x, i.y, i.z, i.param1] for i in leg.items if i.command == MAV_CMD_NAV_WAYPOINT] if leg else [],
            "mavlink_target": leg.target if leg else None,
            "last_observed": self._last_observed(),
            "peers_alive": sorted(b.alive_peers(self.clock.now())),
            "plan_members": sorted(self.plan_members()),
            "links": self.links.snapshot(self.clock.now()),
            "failures": sorted(b.failures),
            "link_ok": self.autopilot.link_ok,
            "recalled": b.recalled,
            "home_bound": self.flight.home_bound,
            "low_fuel": b.low_fuel,
            "counters": self.all_counters(),
            "timing": self.monitor.snapshot(),
            "gc": self.collector.snapshot(),
            "round_ms": self.driver.last_round_ms[-20:],
            "negotiation_ms": percentiles(self.driver.epoch_ms),
            "negotiator": self.negotiator.kind if self.negotiator is not None else None,
            "stalled": self.driver.stalled,
            "no_commitment_epochs": self.driver.no_commitment_epochs,
            "negotiation_ms_samples": self.driver.epoch_ms[-200:],
            "epoch_trace": self.driver.trace.snapshot(),
        }

    def _on_status_query(self, key: str, payload: bytes | None) -> bytes:
        return self.encode(wire.StatusReply(vehicle=self.vid, t=self.clock.now(), status=self.status()))

    def _on_mission_query(self, key: str, payload: bytes | None) -> bytes | None:
        return self._mission_envelope
