"""Autopilot dialects: one module per autopilot family, chosen from the vehicle's HEARTBEAT.

A new autopilot is one module here (a ``Dialect`` subclass and its instance),
one entry in ``DIALECTS`` and one test module (tests/test_autopilot_<name>.py).
"""

from __future__ import annotations

from agentd.autopilot.dialects.ardupilot import ARDUPILOT
from agentd.autopilot.dialects.base import GENERIC, Dialect, Intent
from agentd.autopilot.dialects.px4 import PX4

#: Every known dialect but the generic fallback.
DIALECTS: tuple[Dialect, ...] = (PX4, ARDUPILOT)

_BY_AUTOPILOT = {autopilot: d for d in DIALECTS for autopilot in d.autopilots}
_BY_NAME = {d.name: d for d in (*DIALECTS, GENERIC)}


def dialect_for(autopilot: int) -> Dialect:
    """The dialect of a HEARTBEAT.autopilot value (the generic one if none claims it)."""
    return _BY_AUTOPILOT.get(autopilot, GENERIC)


def dialect_named(name: str) -> Dialect:
    """The dialect called ``name`` ("px4", "ardupilot", "generic"); KeyError if unknown."""
    return _BY_NAME[name]


__all__ = ["ARDUPILOT", "DIALECTS", "GENERIC", "PX4", "Dialect", "Intent", "dialect_for", "dialect_named"]
