"""The ArduPilot dialect: modes per vehicle kind, home in item 0, requested streams, AUTO start, take-off above home."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink
from test_autopilot_udp import ITEMS, ORIGIN, FakeVehicle, run

from agentd.autopilot import Autopilot, dialect_for
from agentd.autopilot.dialects import ARDUPILOT, Intent
from agentd.autopilot.dialects.ardupilot import ARDU_COPTER, ARDU_PLANE, ARDU_ROVER

COPTER, PLANE, ROVER, VTOL = 2, 1, 10, 20  # MAV_TYPE


def test_it_is_chosen_by_the_heartbeat_autopilot_field() -> None:
    assert dialect_for(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) is ARDUPILOT and ARDUPILOT.name == "ardupilot"


def test_modes_are_numbered_per_vehicle_kind() -> None:
    assert ARDUPILOT.set_mode_params(COPTER, Intent.MISSION) == (1.0, 3.0, 0.0)
    assert ARDUPILOT.set_mode_params(PLANE, Intent.MISSION) == (1.0, 10.0, 0.0)
    assert ARDUPILOT.set_mode_params(VTOL, Intent.LAND) == (1.0, 20.0, 0.0)  # QLAND
    assert ARDUPILOT.set_mode_params(ROVER, Intent.HOLD) == (1.0, 4.0, 0.0)  # HOLD before LOITER
    assert ARDUPILOT.set_mode_params(COPTER, Intent.TAKEOFF) is None  # a command, not a mode
    assert ARDUPILOT.set_mode_params(ROVER, Intent.LAND) is None
    assert ARDUPILOT.mode_name(PLANE, 1, 11) == "RTL" and ARDUPILOT.mode_name(COPTER, 1, 99) == "MODE(99)"
    assert ARDUPILOT.mode_name(COPTER, 0, 3) == "BASE(0)"  # custom mode not enabled


def test_every_intent_with_a_mode_reads_back_as_that_mode() -> None:
    for kind, table in ((COPTER, ARDU_COPTER), (PLANE, ARDU_PLANE), (ROVER, ARDU_ROVER)):
        for intent in Intent:
            params = ARDUPILOT.set_mode_params(kind, intent)
            names = ARDUPILOT.intent_mode_names(kind, intent)
            assert names == (frozenset() if params is None else {table[int(params[1])]})


def test_home_is_item_zero_on_the_vehicle() -> None:
    wire = ARDUPILOT.to_vehicle_numbering(ITEMS, ORIGIN)
    assert [it.seq for it in wire] == list(range(len(ITEMS) + 1)) and ARDUPILOT.seq_offset == 1
    assert (wire[0].frame, wire[0].x, wire[0].y, wire[0].z) == (0, 408500000, 142700000, ORIGIN.alt)
    assert ARDUPILOT.from_vehicle_numbering(wire) == list(ITEMS)


def test_take_off_altitude_is_above_home_and_the_mission_starts_in_auto() -> None:
    assert ARDUPILOT.takeoff_param7(30.0, 488.0) == 30.0
    assert (ARDUPILOT.arm_mode, ARDUPILOT.start_mode, ARDUPILOT.start_fallback) == (Intent.GUIDED, Intent.MISSION, None)


def test_connect_requests_the_streams_ardupilot_sends_only_when_asked() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        await _until(lambda: len(_intervals(v)) == 5)
        intervals = _intervals(v)
        assert intervals[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] == 200_000.0  # 5 Hz
        assert set(intervals) == {mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                                  mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
                                  mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE}
        assert all(math.isclose(us, 1e6) for msg, us in intervals.items()
                   if msg != mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT)

    run(body, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)


def _intervals(v: FakeVehicle) -> dict[int, float]:
    return {int(p[0]): p[1] for c, p in v.commands if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}


async def _until(cond: Callable[[], bool], timeout: float = 5.0) -> None:
    """Poll ``cond`` until it holds; AssertionError after ``timeout`` seconds."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        assert loop.time() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)
