"""sitl: everything that stands in for the field, in three subpackages.

- ``sitl.vehicle``: the kinematic MAVLink vehicle, ``sitl --id N`` (PX4-style
  ports, mission protocol, commands, parameters, telemetry);
- ``sitl.batch``: the in-process batch fleet simulator, its scenarios, events
  and baselines, and the paper's experiment, ``sitl experiment``;
- ``sitl.fleet``: the multi-process fleet on localhost (``Fleet``), the demo and
  the field links in network namespaces.

``sitl.kinematics`` is the point-mass model the vehicle and the batch simulator
both fly; ``sitl.cli`` is the ``sitl`` command; ``sitl.testing`` the test support.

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
    "FlightConfig": "sitl.vehicle",
    "FlightMode": "sitl.vehicle",
    "MissionItem": "sitl.vehicle",
    "MissionProtocol": "sitl.vehicle",
    "Timing": "sitl.vehicle",
    "GeoPoint": "agentd.geo",
    "enu_to_geo": "agentd.geo",
    "geo_to_enu": "agentd.geo",
    "run_vehicle": "sitl.vehicle",
    "VehicleLink": "sitl.vehicle",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sitl' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
