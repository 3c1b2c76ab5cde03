"""Perceptions (what reaches the agent) and events (Table 4-2: what they mean to it).

A perception is a frozen fact from one of the three origins of section 3.1:
the vehicle's sensors (autopilot telemetry), the operator (GCS mission and
commands) and the other vehicles (V2V messages). Belief revision turns each
into zero or more events; each event spawns an intention (section 3.4).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from agentd.autopilot.telemetry import Telemetry
from agentd.model.mission import Mission, NoFlyZone, Threat
from agentd.wire import Command, Observation, Proposal, VehicleState


class EventKind(enum.Enum):
    """Table 4-2, plus the decision-epoch clock that starts each negotiation."""

    THREAT = "threat"  # perception of a new threat
    NO_FLY_ZONE = "no_fly_zone"  # perception of a new no-fly zone
    FUEL_LEVEL = "fuel_level"  # the residual fuel crossed the safety threshold
    VEHICLES_MESSAGE = "vehicles_message"  # a new message from another UAV
    COMMAND = "command"  # a new command (or mission) from the GCS
    EPOCH = "epoch"  # a decision epoch began (shared clock)


@dataclass(frozen=True, kw_only=True)
class Event:
    kind: EventKind
    t: float  # mission time the stimulus arrived
    detail: str = ""


@dataclass(frozen=True, kw_only=True)
class TelemetryUpdate:
    telemetry: Telemetry


@dataclass(frozen=True, kw_only=True)
class ItemReached:
    seq: int


@dataclass(frozen=True, kw_only=True)
class MissionAccepted:
    revision: int
    mission: Mission


@dataclass(frozen=True, kw_only=True)
class OperatorCommand:
    command: Command


@dataclass(frozen=True, kw_only=True)
class NewNoFlyZone:
    zone: NoFlyZone


@dataclass(frozen=True, kw_only=True)
class NewThreat:
    threat: Threat


@dataclass(frozen=True, kw_only=True)
class ZonesLifted:
    """The operator removed zones added in flight (ids of no-fly zones and of threats)."""

    no_fly_zones: frozenset[str] = frozenset()
    threats: frozenset[str] = frozenset()


@dataclass(frozen=True, kw_only=True)
class PeerProposal:
    proposal: Proposal


@dataclass(frozen=True, kw_only=True)
class PeerObservation:
    observation: Observation


@dataclass(frozen=True, kw_only=True)
class PeerState:
    state: VehicleState


@dataclass(frozen=True, kw_only=True)
class PeerPresence:
    vehicle: int
    alive: bool


@dataclass(frozen=True, kw_only=True)
class EpochTick:
    epoch: int


Perception = (TelemetryUpdate | ItemReached | MissionAccepted | OperatorCommand | NewNoFlyZone | NewThreat
              | ZonesLifted | PeerProposal | PeerObservation | PeerState | PeerPresence | EpochTick)
