"""Bounds of a plausible mission (docs/MISSION.md, "Bounds").

Past them a value is a typo or an attack, and the planner would build tables or
geometry sized by it.
"""

from __future__ import annotations

DEFAULT_T_W_STEPS = 60  # the planning window when the template gives none
MAX_ID_CHARS = 64  # ids are shown in status lines, logs and key expressions
MAX_NAME_CHARS = 128
MAX_COORD_M = 100_000.0  # a flat east/north frame is only honest within ~100 km of its origin
MAX_POLYGON_POINTS = 1_000
MAX_TARGETS = 500
MAX_VEHICLES = 255  # ids are MAVLink system ids, one byte
MAX_ZONES = 200  # in no_fly_zones, in threats and in roi_holes, each
MAX_TOTAL_POINTS = 5_000  # vertices of every polygon together: the visibility graph grows with them
MAX_RATE_PIECES = 100
MAX_SPEED_MPS = 100.0  # 360 km/h: faster than any surveillance UAV
MAX_ALTITUDE_M = 10_000.0
MAX_STEP_S = 60.0
MAX_WINDOW_STEPS = 3_600  # the planner's tables are sized by the window in steps
MAX_MISSION_S = 30 * 86_400.0  # p_e pieces start within 30 days
MAX_N_NEG = 50
MAX_WEIGHT = 1e6  # costs, penalties, goal weights, fuel burn
MAX_FUEL = 1e12
MAX_REVISION = 2**53 - 1  # exact in a double (JSON, msgpack floats); the GCS uses milliseconds since 1970
