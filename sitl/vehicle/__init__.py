"""The kinematic MAVLink vehicle (``sitl --id N``), a PX4-style stand-in for the autopilot.

``vehicle`` is the sans-IO vehicle (messages in, messages out, time passed in);
``mission_protocol``, ``commands``, ``params`` and ``telemetry`` are its MAVLink
services, ``flight`` and ``items`` what it flies, ``px4_modes`` how it reports
its mode; ``udp`` owns the socket and ``cli`` is the command line.
"""

from sitl.vehicle.flight import FlightConfig
from sitl.vehicle.mission_item import MissionItem
from sitl.vehicle.mission_protocol import MissionProtocol, Timing
from sitl.vehicle.px4_modes import FlightMode
from sitl.vehicle.udp import VehicleLink, run_vehicle
from sitl.vehicle.vehicle import BROADCAST, Faults, Vehicle, VehicleConfig, VehicleStatus

__all__ = [
    "BROADCAST", "Faults", "FlightConfig", "FlightMode", "MissionItem", "MissionProtocol", "Timing", "Vehicle",
    "VehicleConfig", "VehicleLink", "VehicleStatus", "run_vehicle",
]
