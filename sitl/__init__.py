"""sitl: the kinematic MAVLink vehicle stand-in and the in-process batch fleet simulator.

The vehicle's public names are re-exported lazily (PEP 562), so importing
``sitl.kinematics`` for the batch simulator does not pull in pymavlink.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Vehicle": "sitl.vehicle",
    "VehicleConfig": "sitl.vehicle",
    "VehicleStatus": "sitl.vehicle",
    "Faults": "sitl.vehicle",
    "BROADCAST": "sitl.vehicle",
    "FlightConfig": "sitl.vehicle_flight",
    "FlightMode": "sitl.px4_modes",
    "MissionItem": "sitl.mission_item",
    "MissionProtocol": "sitl.mission_protocol",
    "Timing": "sitl.mission_protocol",
    "GeoPoint": "agentd.geo",
    "enu_to_geo": "agentd.geo",
    "geo_to_enu": "agentd.geo",
    "run_vehicle": "sitl.udp",
    "VehicleLink": "sitl.udp",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sitl' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
