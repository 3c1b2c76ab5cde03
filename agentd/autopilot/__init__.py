"""MAVLink autopilot adapter: fly one vehicle (PX4, ArduPilot or the sitl stand-in) over MAVLink 2 / UDP."""

from agentd.autopilot.autopilot import Autopilot, companion_system_id
from agentd.autopilot.codec import MAV_COMP_ID_AUTOPILOT1, MAV_COMP_ID_ONBOARD_COMPUTER, Codec
from agentd.autopilot.command_client import Cmd, CommandResult, CommandTransaction
from agentd.autopilot.dialects import DIALECTS, Dialect, dialect_for
from agentd.autopilot.errors import AutopilotError, CommandError, LinkError, MissionTransferError, TransitionError
from agentd.autopilot.items import (MAV_CMD_NAV_WAYPOINT, MissionItem, home_items, itinerary_to_items, mission_difference,
                                    waypoint_seqs)
from agentd.autopilot.link import Endpoint, UdpLink, default_url, parse_url
from agentd.autopilot.mission_client import MissionDownload, MissionResult, MissionUpload
from agentd.autopilot.modes import Flavour, Intent
from agentd.autopilot.telemetry import Telemetry

__all__ = [
    "Autopilot",
    "AutopilotError",
    "Cmd",
    "Codec",
    "CommandError",
    "CommandResult",
    "CommandTransaction",
    "DIALECTS",
    "Dialect",
    "Endpoint",
    "Flavour",
    "Intent",
    "LinkError",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_COMP_ID_AUTOPILOT1",
    "MAV_COMP_ID_ONBOARD_COMPUTER",
    "MissionDownload",
    "MissionItem",
    "MissionResult",
    "MissionTransferError",
    "MissionUpload",
    "Telemetry",
    "TransitionError",
    "UdpLink",
    "companion_system_id",
    "default_url",
    "dialect_for",
    "home_items",
    "itinerary_to_items",
    "mission_difference",
    "parse_url",
    "waypoint_seqs",
]
