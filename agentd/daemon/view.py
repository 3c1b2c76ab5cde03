"""What the intentions and the message handlers may use of the agent, declared.

Theory of operation. ``Agent`` (``agentd.daemon.agent``) owns everything: the
beliefs, the library, the negotiation driver, the flight director, the
transport, the state dir. Its parts see only a declared slice of it:

- ``IntentionView``: the agent as its four intentions (``intentions/``) see it.
  An intention reads the beliefs, the itinerary library and the configuration,
  asks the agent questions (``valid``, ``can_plan``, ``situation`` …) and tells
  it what to do (``enable``, ``negotiate``, ``hold`` …). It never reaches past
  the agent into its collaborators: the counters it bumps go through ``count``.
  Intentions are built with any object that has these members; tests can hand
  them a stub.
- ``HandlerHost``: the agent state that the message handlers (the ``Inbound``
  and ``Catchup`` mixins) read and feed, plus the few methods one of the two
  mixins calls on the other. The mixins inherit it only for the type checker
  (``Host`` is ``object`` at run time), so it adds nothing to ``Agent``'s class;
  ``tests/test_agent_inprocess.py`` checks that a real ``Agent`` has every
  member named here, and that the intentions and the mixins use no member of
  the agent that is not declared.
"""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Any, Literal, Protocol, TypeVar

from agentd import wire
from agentd.clock import Clock
from agentd.daemon.beliefs import Beliefs
from agentd.daemon.config import DaemonConfig
from agentd.daemon.library import Library
from agentd.daemon.links import LinkMonitor
from agentd.daemon.negotiation import Inbox
from agentd.daemon.perceptions import Perception
from agentd.daemon.zones import ZoneCommands
from agentd.daemon.scheduler import Reaction
from agentd.negotiation import Outcome, Proposal
from agentd.planning.itinerary import Itinerary, VehicleSituation
from agentd.security import ReplayGuard, SigningKey, Verifier
from agentd.store import StateStore
from agentd.transport.base import Transport
from agentd.transport.keys import Keys

M = TypeVar("M")

# The counters an intention bumps (they live with the negotiation's, in the status reply's ``counters``).
IntentionCounter = Literal["planner_calls", "planner_cuts", "cut_negotiations"]


class IntentionView(Protocol):
    """The agent as Reactive, Safe-Path, Planning and Broker see it."""

    # --- what they read
    @property
    def beliefs(self) -> Beliefs: ...

    @property
    def library(self) -> Library: ...

    @property
    def config(self) -> DaemonConfig: ...

    # --- what they ask
    def can_plan(self) -> bool: ...

    def valid(self, it: Itinerary) -> bool: ...

    def itinerary_violated(self) -> bool: ...

    def now_step(self) -> int: ...

    def situation(self) -> VehicleSituation: ...

    def empty_itinerary(self) -> Itinerary: ...

    def keep_commitment_only(self) -> Itinerary: ...

    def peer_proposals(self) -> list[Proposal]: ...

    # --- what they do
    def adopt_tail(self, picked: Itinerary) -> None: ...

    def release_commitment(self) -> None: ...

    def count(self, name: IntentionCounter, n: int = 1) -> None: ...

    async def reroute_committed(self) -> bool: ...

    async def enable(self, it: Itinerary) -> None: ...

    async def negotiate(self, reaction: Reaction, deadline: float) -> Outcome: ...

    async def abstain(self) -> None: ...

    async def go_home(self, why: str) -> None: ...

    async def hold(self) -> None: ...


class HandlerHost(Protocol):
    """The agent as its message handlers (``Inbound``, ``Catchup``) see it: its state and their calls across."""

    vid: int
    beliefs: Beliefs
    clock: Clock
    keys: Keys
    transport: Transport
    verifier: Verifier
    store: StateStore
    queue: asyncio.Queue[Perception]
    inbox: Inbox
    links: LinkMonitor
    counters: dict[str, int]
    zone_commands: ZoneCommands  # the zone commands taken in flight for the mission flown (zones.py)
    _seen_obs: set[tuple[int, int]]  # (vehicle, seq) of the observations logged
    vehicle_key: SigningKey | None  # our own key (agentd --vehicle-key): signs what we publish, with identity on
    replay_guard: ReplayGuard  # the newest verified message per (peer, type), with identity on
    # the three the handlers assign carry a value here only so that the type checker keeps these types for them
    # (an assignment in a mixin would redefine a bare declaration); Host is object at run time, so Agent gets none
    _mission_envelope: bytes | None = None  # the GCS's signed mission, served to peers (None: from a file)
    _mission_issued_at: float | None = None  # when the GCS signed it
    _telemetry_at: float = 0.0  # loop time of the last telemetry perception queued
    _last_catchup: dict[str, float]  # loop time of the last catch-up query, per what was asked

    # --- Catchup's, called by Inbound
    def _catch_up(self, peer: wire.VehicleState) -> None: ...

    def _take_constraint(self, cmd: wire.Command, envelope: bytes, digest: str, source: str) -> bool: ...

    def _check_zone_command(self, kind: str, args: dict[str, Any]) -> None: ...

    def _addressed(self, cmd: wire.Command) -> bool: ...

    # --- Inbound's, called by Catchup
    def _decoded(self, payload: bytes, cls: type[M], what: str, vehicle: int | None = None) -> M | None: ...

    def encode(self, msg: wire.Message) -> bytes: ...  # signed with our key when the mission lists vehicle keys


    def _refuse(self, event: str, kind: str, reason: str, detail: object, *, logged: bool = False) -> None: ...

    def _on_mission(self, key: str, payload: bytes) -> None: ...

    def _revision_problem(self, cmd: wire.Command) -> str | None: ...

    def _add_constraint(self, kind: str, args: dict[str, Any]) -> None: ...


if TYPE_CHECKING:
    Host = HandlerHost
else:
    Host = object  # the mixins' base: the declaration above for the type checker, nothing at run time

__all__ = ["HandlerHost", "Host", "IntentionCounter", "IntentionView"]
