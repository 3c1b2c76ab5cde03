"""``Dialect``: the conventions of one autopilot family, and the generic one the others refine.

Everything the adapter does the same way on every autopilot lives in
``procedures.py`` and ``autopilot.py``; everything an autopilot does its own way
is a field or a method here, overridden by that autopilot's module (``px4.py``,
``ardupilot.py``). The base class is the generic autopilot: standard commands
only, no custom modes, item 0 is the first real item, take-off altitude above
mean sea level as the MAVLink spec says. Dialects are stateless singletons:
the per-vehicle fact they need (HEARTBEAT.type) is passed in.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence

from agentd.autopilot.items import MissionItem
from agentd.model.mission import GeoOrigin

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

#: (message id, rate in Hz): one telemetry stream to ask for with MAV_CMD_SET_MESSAGE_INTERVAL.
Stream = tuple[int, float]
#: (param1, param2, param3) of MAV_CMD_DO_SET_MODE.
SetMode = tuple[float, float, float]


class Intent(enum.Enum):
    """What we want the vehicle to do, independently of the autopilot."""

    MISSION = "mission"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"
    GUIDED = "guided"


class Dialect:
    """One autopilot family's conventions; this base is the generic (command-only) autopilot."""

    #: Short name, used in logs and as the ``Flavour`` value.
    name: str = "generic"
    #: The HEARTBEAT.autopilot (MAV_AUTOPILOT) values this dialect speaks for.
    autopilots: frozenset[int] = frozenset()
    #: The vehicle's item number minus ours (1 where the vehicle keeps home in item 0).
    seq_offset: int = 0
    #: Telemetry the vehicle streams only when asked, requested once at connect.
    streams: tuple[Stream, ...] = ()
    #: Mode to enter before arming (None: arm in whatever mode the vehicle is in).
    arm_mode: Intent | None = None
    #: Mode to enter after take-off and before MAV_CMD_MISSION_START (None: the command alone starts it).
    start_mode: Intent | None = None
    #: Mode that starts the mission when MAV_CMD_MISSION_START is unsupported (None: nothing else to try).
    start_fallback: Intent | None = None
    #: Mode that holds position (None: MAV_CMD_DO_PAUSE_CONTINUE instead).
    hold_mode: Intent | None = None

    def __repr__(self) -> str:
        return f"<{self.name} dialect>"

    def mode_name(self, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
        """A readable name for the mode in a HEARTBEAT ("AUTO.MISSION", "RTL", ...)."""
        return f"BASE({base_mode})"

    def set_mode_params(self, vehicle_type: int, intent: Intent) -> SetMode | None:
        """MAV_CMD_DO_SET_MODE parameters for ``intent``; None if the autopilot has no such mode."""
        return None

    def reported_custom_mode(self, params: SetMode) -> int:
        """HEARTBEAT.custom_mode of a vehicle that obeyed DO_SET_MODE with ``params``."""
        raise NotImplementedError(f"the {self.name} dialect has no custom modes")

    def intent_mode_names(self, vehicle_type: int, intent: Intent) -> frozenset[str]:
        """The ``mode_name`` values a vehicle reports once it is in ``intent``."""
        params = self.set_mode_params(vehicle_type, intent)
        if params is None:
            return frozenset()
        custom = self.reported_custom_mode(params)
        return frozenset({self.mode_name(vehicle_type, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)})

    def to_vehicle_numbering(self, items: Sequence[MissionItem], origin: GeoOrigin) -> list[MissionItem]:
        """Our items (seq 0..n-1, already checked) as the vehicle numbers them."""
        return list(items)

    def from_vehicle_numbering(self, items: Sequence[MissionItem]) -> list[MissionItem]:
        """The vehicle's items in our numbering."""
        return list(items)

    def takeoff_param7(self, above_home_m: float, home_amsl_m: float) -> float:
        """MAV_CMD_NAV_TAKEOFF param7 for a climb to ``above_home_m`` (the spec: metres AMSL)."""
        return home_amsl_m + above_home_m


#: The autopilot that follows none of the known conventions.
GENERIC = Dialect()
