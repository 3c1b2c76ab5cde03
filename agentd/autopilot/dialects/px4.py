"""PX4 (and the ``sitl`` stand-in, which reports itself as PX4).

- Modes: ``custom_mode = main << 16 | sub << 24`` (px4_custom_mode.h);
  MAV_CMD_DO_SET_MODE takes the main and sub mode as param2 and param3.
- Numbering: item 0 is the first real item (no home item).
- Streams: PX4 streams everything we use by default; nothing to request.
- Mission start: arm, take off, MAV_CMD_MISSION_START; if that command is
  unsupported, the AUTO.MISSION mode starts it.
- Take-off: param7 above mean sea level, as the MAVLink spec says (the base).
"""

from __future__ import annotations

from agentd.autopilot.dialects.base import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Dialect, Intent, SetMode

MAV_AUTOPILOT_PX4 = 12

# Main modes, and the sub modes of AUTO.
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
_AUTO = 4


def custom_mode(main: int, sub: int) -> int:
    """PX4's HEARTBEAT.custom_mode for a main and sub mode."""
    return main << 16 | sub << 24


class Px4(Dialect):
    """PX4's conventions; see the module docstring."""

    name = "px4"
    autopilots = frozenset({MAV_AUTOPILOT_PX4})
    start_fallback = Intent.MISSION
    hold_mode = Intent.HOLD

    def mode_name(self, vehicle_type: int, base_mode: int, custom_mode: int) -> str:
        """"AUTO.MISSION", "POSCTL", ...: the main mode, and the sub mode within AUTO."""
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return super().mode_name(vehicle_type, base_mode, custom_mode)
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN.get(main, f"MAIN({main})")
        if main == _AUTO:
            return f"{name}.{PX4_AUTO_SUB.get(sub, f'SUB({sub})')}"
        return name

    def set_mode_params(self, vehicle_type: int, intent: Intent) -> SetMode | None:
        """(custom-mode flag, main, sub): PX4 has a mode for every intent."""
        main, sub = PX4_INTENT[intent]
        return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)

    def reported_custom_mode(self, params: SetMode) -> int:
        """The packed main and sub mode."""
        return custom_mode(int(params[1]), int(params[2]))


PX4 = Px4()
