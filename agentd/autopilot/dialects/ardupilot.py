"""ArduPilot (Copter, Plane, Rover).

- Modes: one number per mode, numbered per vehicle kind (HEARTBEAT.type picks
  copter, plane or rover); MAV_CMD_DO_SET_MODE takes the number as param2.
- Numbering: ArduPilot keeps home in item 0, so our item i is its item i+1;
  uploads get a placeholder home first (ArduPilot overwrites it with the real one).
- Streams: ArduPilot streams only what a GCS asks for; the telemetry we use is
  requested with MAV_CMD_SET_MESSAGE_INTERVAL at connect.
- Mission start: GUIDED mode to arm, arm, take off, AUTO mode, then
  MAV_CMD_MISSION_START (an unsupported one is fine: AUTO already flies it).
- Take-off: param7 above home, not above mean sea level.
"""

from __future__ import annotations

from collections.abc import Sequence

from agentd.autopilot.dialects.base import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Dialect, Intent, SetMode, Stream
from agentd.autopilot.items import MAV_CMD_NAV_WAYPOINT, MissionItem
from agentd.model.mission import GeoOrigin

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_FRAME_GLOBAL = 0

# The modes we may ask for or report, per vehicle kind.
ARDU_COPTER = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 16: "POSHOLD", 17: "BRAKE"}
ARDU_PLANE = {0: "MANUAL", 5: "FBWA", 10: "AUTO", 11: "RTL", 12: "LOITER", 15: "GUIDED", 20: "QLAND"}
ARDU_ROVER = {0: "MANUAL", 4: "HOLD", 5: "LOITER", 10: "AUTO", 11: "RTL", 15: "GUIDED"}
_INTENT_NAMES: dict[Intent, tuple[str, ...]] = {
    Intent.MISSION: ("AUTO",),
    Intent.HOLD: ("LOITER", "HOLD"),
    Intent.RTL: ("RTL",),
    Intent.LAND: ("LAND", "QLAND"),
    Intent.GUIDED: ("GUIDED",),
}
_PLANE_TYPES = {1, 16, 19, 20, 21, 22, 23, 24, 25}  # fixed wing, flapping wing, VTOLs
_ROVER_TYPES = {10, 11}  # ground rover, surface boat
# GLOBAL_POSITION_INT, SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT, EXTENDED_SYS_STATE
_STREAMS: tuple[Stream, ...] = ((33, 5.0), (1, 1.0), (24, 1.0), (42, 1.0), (245, 1.0))


def mode_table(vehicle_type: int) -> dict[int, str]:
    """The mode numbers of the ArduPilot firmware flying a vehicle of MAV_TYPE ``vehicle_type``."""
    if vehicle_type in _PLANE_TYPES:
        return ARDU_PLANE
    if vehicle_type in _ROVER_TYPES:
        return ARDU_ROVER
    return ARDU_COPTER


class ArduPilot(Dialect):
    """ArduPilot's conventions; see the module docstring."""

    name = "ardupilot"
    autopilots = frozenset({MAV_AUTOPILOT_ARDUPILOTMEGA})
    seq_offset = 1
    streams = _STREAMS
    arm_mode = Intent.GUIDED
    start_mode = Intent.MISSION
    hold_mode = Intent.HOLD

    def mode_name(self, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
        """The firmware's own name for its mode number ("AUTO", "RTL", ...)."""
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return super().mode_name(vehicle_type, base_mode, custom_mode)
        return mode_table(vehicle_type).get(custom_mode, f"MODE({custom_mode})")

    def set_mode_params(self, vehicle_type: int, intent: Intent) -> SetMode | None:
        """(custom-mode flag, mode number, 0); None where this vehicle kind has no such mode (e.g. take-off)."""
        names = _INTENT_NAMES.get(intent, ())
        for number, name in mode_table(vehicle_type).items():
            if name in names:
                return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0
        return None

    def reported_custom_mode(self, params: SetMode) -> int:
        """The mode number itself."""
        return int(params[1])

    def to_vehicle_numbering(self, items: Sequence[MissionItem], origin: GeoOrigin) -> list[MissionItem]:
        """A placeholder home at the mission origin as item 0, then ours shifted by one."""
        home = MissionItem(seq=0, frame=MAV_FRAME_GLOBAL, command=MAV_CMD_NAV_WAYPOINT,
                           x=round(origin.lat * 1e7), y=round(origin.lon * 1e7), z=origin.alt)
        return [home] + [it.with_seq(i + 1) for i, it in enumerate(items)]

    def from_vehicle_numbering(self, items: Sequence[MissionItem]) -> list[MissionItem]:
        """The home item dropped, the rest renumbered from 0."""
        return [it.with_seq(i) for i, it in enumerate(items[1:])]

    def takeoff_param7(self, above_home_m: float, home_amsl_m: float) -> float:
        """Above home: ArduPilot reads NAV_TAKEOFF's altitude relative to home."""
        return above_home_m


ARDUPILOT = ArduPilot()
