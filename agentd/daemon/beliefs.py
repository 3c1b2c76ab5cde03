"""The agent's beliefs (Table 3-1) and the belief-revision lookup table (section 3.3).

``Beliefs`` is the one store of what the vehicle believes. ``revise`` is the
paper's belief revision function: a static table from the *kind* of a
perception to the function that updates the beliefs and returns the events
(Table 4-2) the change raises. Nothing here does I/O; the Reactive intention
calls ``revise`` and spawns the intentions the events ask for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

from agentd.model.geometry import Geometry
from agentd.model.mission import Goal, GoalConfig, Mission, Point
from agentd.model.problem import Problem
from agentd.model.template import parse_goal
from agentd.planning.itinerary import Itinerary
from agentd.daemon.perceptions import (
    EpochTick,
    Event,
    EventKind,
    ItemReached,
    MissionAccepted,
    NewNoFlyZone,
    NewThreat,
    OperatorCommand,
    PeerObservation,
    PeerPresence,
    PeerProposal,
    PeerState,
    Perception,
    TelemetryUpdate,
    ZonesLifted,
)
from agentd.wire import Proposal, VehicleState


FUEL_RECHECK_M = 5.0  # metres flown before the low-fuel threshold is computed again (Beliefs.fuel_threshold)


@dataclass
class PeerBelief:
    """D_LAST: the last data each other vehicle sent."""

    alive: bool = False  # its liveliness token is up
    proposal: Proposal | None = None
    state: VehicleState | None = None
    verified_at: float | None = None  # mission time its last message signed with its key arrived (identity on)
    down_at: float | None = None  # mission time its token last went down

    def token(self, alive: bool, t: float) -> None:
        """Its liveliness token went up or down at mission time ``t``."""
        if self.alive and not alive:
            self.down_at = t
        self.alive = alive


@dataclass
class Beliefs:
    """Table 3-1, plus the shared idleness picture and the agreed itinerary."""

    vehicle: int
    mission: Mission | None = None  # W, W_NFZ, W_TH, T, t_OBS, v0, f_min, P_E, C_E, x_HOME
    revision: int = 0
    geometry: Geometry | None = None
    problem: Problem | None = None
    position: Point | None = None  # x_i(t), metres east/north
    alt: float | None = None
    fuel: float | None = None  # f_i
    failures: set[str] = field(default_factory=set)  # F(t)
    peers: dict[int, PeerBelief] = field(default_factory=dict)
    last_obs: list[int] = field(default_factory=list)  # per target index, step of last observation
    itinerary: Itinerary | None = None  # the agreed itinerary being flown
    goal: GoalConfig = field(default_factory=GoalConfig)
    recalled: bool = False  # GCS asked this vehicle home
    holding: bool = False  # GCS asked this vehicle to hold
    low_fuel: bool = False
    mode: str = "UNKNOWN"
    epoch: int = -1
    mission_start: float = 0.0  # mission time at which the current mission was accepted
    idle_since: int = 0  # step from which a target not yet observed counts as unobserved (differs per vehicle)
    # the last exact fuel threshold: (problem it was computed on, position, value); see ``fuel_threshold``
    _fuel_at: tuple[Problem, Point, float] | None = field(default=None, repr=False, compare=False)
    # Mission seconds a peer may go without a verified message and still count as present, when the mission
    # lists vehicle keys (a liveliness token cannot be signed: anyone can declare one); None: the token decides.
    presence_s: float | None = None
    seen_caught_up: int = 0  # targets whose later observation came from a peer's state (its message was missed)
    seen_refused: int = 0  # peer states whose ``seen`` was not taken: another revision or target count, or the future

    @property
    def ready(self) -> bool:
        return self.problem is not None and self.position is not None

    def alive_peers(self, now: float | None = None, *, grace: float = 0.0) -> frozenset[int]:
        """The peers present at mission time ``now``: token up and, with identity on, a verified message lately.

        ``grace`` (mission s): also the peers that were present until less than that long ago (the plan's members,
        which a link dropping for a moment must not change).
        """
        # only vehicles of the current mission are peers: a token seen before it (or for an id it dropped) is not
        members = None if self.mission is None else {v.id for v in self.mission.vehicles}
        return frozenset(v for v, p in self.peers.items() if v != self.vehicle and (members is None or v in members)
                         and self._up_lately(p, now, grace) and self._heard_lately(p, now, grace))

    @staticmethod
    def _up_lately(p: PeerBelief, now: float | None, grace: float) -> bool:
        return p.alive or (grace > 0 and now is not None and p.down_at is not None and now - p.down_at <= grace)

    def _heard_lately(self, p: PeerBelief, now: float | None, grace: float = 0.0) -> bool:
        if self.presence_s is None:
            return True
        return p.verified_at is not None and now is not None and now - p.verified_at <= self.presence_s + grace

    def fuel_threshold(self) -> float:
        """The safety threshold: f_min plus the fuel to visit the cheapest target and still get home.

        Below it no visit is possible with the reserve the planner keeps, so the
        vehicle can do nothing useful but return (section 3.4's home itinerary).
        Computed anew once the vehicle has moved ``FUEL_RECHECK_M`` from where it
        was last computed (or the problem changed): each computation is a shortest
        path around the zones to every target, and telemetry comes several times a
        second; the threshold moves by the fuel for at most that distance between.
        """
        assert self.mission is not None and self.geometry is not None and self.position is not None
        assert self.problem is not None
        cached = self._fuel_at
        if (cached is not None and cached[0] is self.problem
                and math.hypot(self.position[0] - cached[1][0], self.position[1] - cached[1][1]) < FUEL_RECHECK_M):
            return cached[2]
        value = self._fuel_threshold_now()
        self._fuel_at = (self.problem, self.position, value)
        return value

    def _fuel_threshold_now(self) -> float:
        assert self.mission is not None and self.geometry is not None and self.position is not None
        assert self.problem is not None
        fuel = self.mission.fuel
        here = self.geometry.nearest_free(self.position)
        home_m = self.problem.home_m[self.vehicle]
        # one batch query (one visibility scan and one Dijkstra for all the targets): the same lengths as a
        # distance() call per target, at less than half the cost
        to_targets = self.geometry.legs([(here, p) for p in self.problem.positions])
        # the target the vehicle sits on does not count: the planner never re-picks it at once
        cheapest = min((d + home_m[k] for k, (_, d) in enumerate(to_targets) if d > 1.0), default=0.0)
        return fuel.f_min + fuel.burn_per_m * cheapest

    def seen(self) -> tuple[int, ...]:
        """Each target's last observation step as a state carries it (``wire.VehicleState.seen``): 0 for none yet.

        A target not observed since this vehicle took the mission holds that
        instant (``idle_since``), which differs per vehicle: on the wire it is 0.
        """
        if self.problem is None:
            return ()
        return tuple(s if s > self.idle_since else 0 for s in self.last_obs)

    def catch_up(self, state: VehicleState, t: float) -> int:
        """Take the later observations a peer's state says it knows of; how many targets that brought news of.

        Observation messages lost on the link or during a cut would otherwise
        stay missing until each target is observed again, and the halves of a
        healed partition would plan from different idleness. A state of another
        mission revision or target count is refused whole, as is one naming a
        step in the future (more than 2 steps: clocks are shared, but a state
        is a moment old): none of it is news we could trust.
        """
        seen = state.seen
        if not seen or self.mission is None:
            return 0
        if state.revision != self.revision or len(seen) != len(self.last_obs):
            self.seen_refused += 1
            return 0
        if max(seen) > math.floor(t / self.mission.step_s) + 2:
            self.seen_refused += 1
            return 0
        news = 0
        for k, s in enumerate(seen):
            if s > self.last_obs[k]:
                self.last_obs[k] = s
                news += 1
        self.seen_caught_up += news
        return news

    def observe(self, target: str, t: float) -> bool:
        """Record an observation (any vehicle's) completed at mission time ``t``; True if it is news."""
        if self.problem is None or self.mission is None or target not in self.problem.index:
            return False
        k = self.problem.index[target]
        step = int(math.floor(t / self.mission.step_s + 1e-9))
        if step > self.last_obs[k]:
            self.last_obs[k] = step
            return True
        return False


def install_mission(b: Beliefs, revision: int, mission: Mission, now: float) -> None:
    """Adopt a mission template: geometry, problem, a fresh idleness picture, its goal."""
    geometry = Geometry.from_mission(mission)
    b.mission, b.revision, b.geometry = mission, revision, geometry
    b.problem = Problem(mission, geometry)
    start = int(math.floor(now / mission.step_s))
    b.last_obs = [start] * b.problem.n
    b.idle_since = start
    b.mission_start = now
    b.goal = mission.goal
    b.itinerary = None


def _rebuild(b: Beliefs, mission: Mission, geometry: Geometry) -> None:
    last = list(b.last_obs)
    b.mission, b.geometry = mission, geometry
    b.problem = Problem(mission, geometry)
    b.last_obs = last


# --- the lookup table: one small function per perception kind ---------------------------

def _telemetry(b: Beliefs, p: TelemetryUpdate, t: float) -> list[Event]:
    tel = p.telemetry
    if tel.east is not None and tel.north is not None:
        b.position = (tel.east, tel.north)
    b.alt = tel.alt
    b.mode = tel.mode
    events: list[Event] = []
    if tel.gps_ok is False:
        b.failures.add("gps")
    else:
        b.failures.discard("gps")
    if tel.fuel is not None:
        b.fuel = tel.fuel
        if b.mission is not None and b.position is not None and b.mission.fuel.burn_per_m > 0:
            # Sticky: a vehicle sent home for fuel does not turn back when home gets closer.
            if not b.low_fuel and tel.fuel < b.fuel_threshold():
                b.low_fuel = True
                events.append(Event(kind=EventKind.FUEL_LEVEL, t=t, detail=f"low ({tel.fuel:.1f})"))
    return events


def _reached(b: Beliefs, p: ItemReached, t: float) -> list[Event]:
    return []  # the flight director turns reached items into observations


def _mission(b: Beliefs, p: MissionAccepted, t: float) -> list[Event]:
    install_mission(b, p.revision, p.mission, t)
    return [Event(kind=EventKind.COMMAND, t=t, detail=f"mission revision {p.revision}")]


def _command(b: Beliefs, p: OperatorCommand, t: float) -> list[Event]:
    c = p.command
    if c.kind == "rtl":
        b.recalled, b.holding = True, False
    elif c.kind == "hold":
        b.holding = True
    elif c.kind == "resume":
        b.recalled = b.holding = False
    elif c.kind == "goal":  # checked on arrival (inbound.py): this only reads it
        b.goal = parse_goal(c.args, source="goal command")
    return [Event(kind=EventKind.COMMAND, t=t, detail=c.kind)]


def _nfz(b: Beliefs, p: NewNoFlyZone, t: float) -> list[Event]:
    assert b.mission is not None and b.geometry is not None
    mission = replace(b.mission, no_fly_zones=b.mission.no_fly_zones + (p.zone,))
    _rebuild(b, mission, b.geometry.with_no_fly_zone(p.zone))
    return [Event(kind=EventKind.NO_FLY_ZONE, t=t, detail=p.zone.id)]


def _threat(b: Beliefs, p: NewThreat, t: float) -> list[Event]:
    assert b.mission is not None and b.geometry is not None
    mission = replace(b.mission, threats=b.mission.threats + (p.threat,))
    _rebuild(b, mission, b.geometry.with_threat(p.threat))
    return [Event(kind=EventKind.THREAT, t=t, detail=p.threat.id)]


def _zones_lifted(b: Beliefs, p: ZonesLifted, t: float) -> list[Event]:
    assert b.mission is not None
    mission = replace(b.mission, no_fly_zones=tuple(z for z in b.mission.no_fly_zones if z.id not in p.no_fly_zones),
                      threats=tuple(z for z in b.mission.threats if z.id not in p.threats))
    _rebuild(b, mission, Geometry.from_mission(mission))
    return [Event(kind=EventKind.COMMAND, t=t, detail="zones lifted: " + ",".join(sorted(p.no_fly_zones | p.threats)))]


def _peer_proposal(b: Beliefs, p: PeerProposal, t: float) -> list[Event]:
    peer = b.peers.setdefault(p.proposal.vehicle, PeerBelief())
    peer.proposal = p.proposal
    return [Event(kind=EventKind.VEHICLES_MESSAGE, t=t, detail="proposal")]


def _peer_obs(b: Beliefs, p: PeerObservation, t: float) -> list[Event]:
    b.observe(p.observation.target, p.observation.t)
    return [Event(kind=EventKind.VEHICLES_MESSAGE, t=t, detail="observation")]


def _peer_state(b: Beliefs, p: PeerState, t: float) -> list[Event]:
    b.peers.setdefault(p.state.vehicle, PeerBelief()).state = p.state
    b.catch_up(p.state, t)
    return []


def _presence(b: Beliefs, p: PeerPresence, t: float) -> list[Event]:
    b.peers.setdefault(p.vehicle, PeerBelief()).token(p.alive, t)
    return [Event(kind=EventKind.VEHICLES_MESSAGE, t=t, detail=f"vehicle {p.vehicle} {'up' if p.alive else 'down'}")]


def _epoch(b: Beliefs, p: EpochTick, t: float) -> list[Event]:
    b.epoch = p.epoch
    return [Event(kind=EventKind.EPOCH, t=t, detail=str(p.epoch))]


REVISION_TABLE: dict[type, Callable[[Beliefs, object, float], list[Event]]] = {
    TelemetryUpdate: _telemetry,  # type: ignore[dict-item]
    ItemReached: _reached,  # type: ignore[dict-item]
    MissionAccepted: _mission,  # type: ignore[dict-item]
    OperatorCommand: _command,  # type: ignore[dict-item]
    NewNoFlyZone: _nfz,  # type: ignore[dict-item]
    NewThreat: _threat,  # type: ignore[dict-item]
    ZonesLifted: _zones_lifted,  # type: ignore[dict-item]
    PeerProposal: _peer_proposal,  # type: ignore[dict-item]
    PeerObservation: _peer_obs,  # type: ignore[dict-item]
    PeerState: _peer_state,  # type: ignore[dict-item]
    PeerPresence: _presence,  # type: ignore[dict-item]
    EpochTick: _epoch,  # type: ignore[dict-item]
}


def revise(b: Beliefs, perception: Perception, t: float) -> list[Event]:
    """brf(Bel, ρ): update the beliefs from one perception; return the events it raises."""
    handler = REVISION_TABLE.get(type(perception))
    if handler is None:
        raise TypeError(f"no belief revision rule for {type(perception).__name__}")
    if b.mission is None and not isinstance(perception, (MissionAccepted, TelemetryUpdate, PeerPresence, PeerState, EpochTick, PeerProposal)):
        return []  # nothing to revise against before a mission is known
    return handler(b, perception, t)
