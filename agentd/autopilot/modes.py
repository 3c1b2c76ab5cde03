"""Flight modes by intent, for any autopilot: the vocabulary, and lookups by ``Flavour``.

The numbers themselves live in each autopilot's dialect
(``agentd/autopilot/dialects/``): PX4 packs a main and a sub mode into
HEARTBEAT.custom_mode, ArduPilot numbers its modes per vehicle kind. Which
dialect applies comes from HEARTBEAT.autopilot (and, for ArduPilot,
HEARTBEAT.type). The adapter asks for modes by intent (``Intent``), never by
number, so the daemon does not care which autopilot it flies. The functions
here name the dialect by its ``Flavour`` for callers that hold no dialect.
"""

from __future__ import annotations

import enum

from agentd.autopilot.dialects import DIALECTS, GENERIC, Dialect, dialect_for, dialect_named
from agentd.autopilot.dialects.ardupilot import MAV_AUTOPILOT_ARDUPILOTMEGA
from agentd.autopilot.dialects.base import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, Intent, SetMode
from agentd.autopilot.dialects.px4 import MAV_AUTOPILOT_PX4, PX4, PX4_INTENT
from agentd.autopilot.dialects.px4 import custom_mode as _px4_custom_mode

#: Which autopilot convention the vehicle follows: one member per dialect (PX4, ARDUPILOT, GENERIC, ...),
#: built from the registry so that a new dialect needs no edit here.
Flavour = enum.Enum(  # type: ignore[misc]
    "Flavour", [(d.name.upper(), d.name) for d in (*DIALECTS, GENERIC)], module=__name__, qualname="Flavour")

__all__ = [
    "Flavour", "Intent", "MAV_AUTOPILOT_ARDUPILOTMEGA", "MAV_AUTOPILOT_PX4", "MAV_MODE_FLAG_CUSTOM_MODE_ENABLED",
    "MAV_MODE_FLAG_SAFETY_ARMED", "dialect_of", "flavour_of", "intent_mode_names", "mode_name", "px4_custom_mode",
    "set_mode_params",
]


def dialect_of(flavour: Flavour) -> Dialect:
    """The dialect a ``Flavour`` names."""
    return dialect_named(flavour.value)


def flavour_of(autopilot: int) -> Flavour:
    """The convention of a HEARTBEAT.autopilot value."""
    return Flavour(dialect_for(autopilot).name)


def mode_name(flavour: Flavour, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
    """A readable name for the mode in a HEARTBEAT ("AUTO.MISSION", "RTL", ...)."""
    return dialect_of(flavour).mode_name(vehicle_type, base_mode, custom_mode)


def px4_custom_mode(intent: Intent) -> int:
    """PX4's HEARTBEAT.custom_mode for ``intent`` (what a PX4 vehicle reports once in it)."""
    return _px4_custom_mode(*PX4_INTENT[intent])


def set_mode_params(flavour: Flavour, vehicle_type: int, intent: Intent) -> SetMode | None:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for ``intent``; None if the autopilot has no such mode."""
    return dialect_of(flavour).set_mode_params(vehicle_type, intent)


def intent_mode_names(flavour: Flavour, vehicle_type: int, intent: Intent) -> frozenset[str]:
    """The ``mode_name`` values a vehicle reports once it is in ``intent``."""
    return dialect_of(flavour).intent_mode_names(vehicle_type, intent)
