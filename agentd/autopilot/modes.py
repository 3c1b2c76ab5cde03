"""Flight modes: naming the vehicle's mode from its HEARTBEAT, and asking for one.

The only place where PX4 and ArduPilot differ in a way the adapter must know.
Both put their own mode numbers in HEARTBEAT.custom_mode and accept
MAV_CMD_DO_SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1, but:

- PX4 packs a main mode and a sub mode: ``custom_mode = main << 16 | sub << 24``,
  and MAV_CMD_DO_SET_MODE takes them as param2 and param3;
- ArduPilot numbers its modes per vehicle kind (copter, plane, rover) and takes
  the number as param2.

Which convention applies comes from HEARTBEAT.autopilot (and, for ArduPilot,
HEARTBEAT.type). The adapter asks for modes by intent (``Intent``), never by
number, so the daemon does not care which autopilot it flies.
"""

from __future__ import annotations

import enum

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class Flavour(enum.Enum):
    """Which autopilot convention the vehicle follows."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    GENERIC = "generic"  # neither: only commands, no custom modes


def flavour_of(autopilot: int) -> Flavour:
    """The convention of a HEARTBEAT.autopilot value."""
    if autopilot == MAV_AUTOPILOT_PX4:
        return Flavour.PX4
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return Flavour.ARDUPILOT
    return Flavour.GENERIC


class Intent(enum.Enum):
    """What we want the vehicle to do, independently of the autopilot."""

    MISSION = "mission"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"
    GUIDED = "guided"


# PX4: main modes, and the sub modes of AUTO (px4_custom_mode.h).
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND", 8: "FOLLOW_TARGET", 9: "PRECLAND"}
PX4_INTENT = {
    Intent.MISSION: (4, 4),
    Intent.HOLD: (4, 3),
    Intent.RTL: (4, 5),
    Intent.LAND: (4, 6),
    Intent.TAKEOFF: (4, 2),
    Intent.GUIDED: (6, 0),  # OFFBOARD
}

# ArduPilot: the modes we may ask for or report, per vehicle kind.
ARDU_COPTER = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 16: "POSHOLD", 17: "BRAKE"}
ARDU_PLANE = {0: "MANUAL", 5: "FBWA", 10: "AUTO", 11: "RTL", 12: "LOITER", 15: "GUIDED", 20: "QLAND"}
ARDU_ROVER = {0: "MANUAL", 4: "HOLD", 5: "LOITER", 10: "AUTO", 11: "RTL", 15: "GUIDED"}
_ARDU_INTENT_NAMES = {
    Intent.MISSION: "AUTO",
    Intent.HOLD: ("LOITER", "HOLD"),
    Intent.RTL: "RTL",
    Intent.LAND: ("LAND", "QLAND"),
    Intent.GUIDED: "GUIDED",
}
_PLANE_TYPES = {1, 16, 19, 20, 21, 22, 23, 24, 25}  # fixed wing, flapping wing, VTOLs
_ROVER_TYPES = {10, 11}  # ground rover, surface boat


def _ardu_table(vehicle_type: int) -> dict[int, str]:
    if vehicle_type in _PLANE_TYPES:
        return ARDU_PLANE
    if vehicle_type in _ROVER_TYPES:
        return ARDU_ROVER
    return ARDU_COPTER


def mode_name(flavour: Flavour, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
    """A readable name for the mode in a HEARTBEAT ("AUTO.MISSION", "RTL", ...)."""
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or flavour is Flavour.GENERIC:
        return f"BASE({base_mode})"
    if flavour is Flavour.PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN.get(main, f"MAIN({main})")
        if main == 4:
            return f"{name}.{PX4_AUTO_SUB.get(sub, f'SUB({sub})')}"
        return name
    return _ardu_table(vehicle_type).get(custom_mode, f"MODE({custom_mode})")


def px4_custom_mode(intent: Intent) -> int:
    """PX4's HEARTBEAT.custom_mode for ``intent`` (what a PX4 vehicle reports once in it)."""
    main, sub = PX4_INTENT[intent]
    return main << 16 | sub << 24


def set_mode_params(flavour: Flavour, vehicle_type: int, intent: Intent) -> tuple[float, float, float] | None:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for ``intent``; None if the autopilot has no such mode."""
    if flavour is Flavour.PX4:
        main, sub = PX4_INTENT[intent]
        return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)
    if flavour is Flavour.ARDUPILOT:
        wanted = _ARDU_INTENT_NAMES.get(intent)
        names = (wanted,) if isinstance(wanted, str) else (wanted or ())
        table = _ardu_table(vehicle_type)
        for number, name in table.items():
            if name in names:
                return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(number), 0.0
    return None


def intent_mode_names(flavour: Flavour, vehicle_type: int, intent: Intent) -> frozenset[str]:
    """The ``mode_name`` values a vehicle reports once it is in ``intent``."""
    params = set_mode_params(flavour, vehicle_type, intent)
    if params is None:
        return frozenset()
    if flavour is Flavour.PX4:
        return frozenset({mode_name(flavour, vehicle_type, 1, px4_custom_mode(intent))})
    return frozenset({mode_name(flavour, vehicle_type, 1, int(params[1]))})
