"""The PX4 dialect (also the sitl's): packed main/sub modes, no home item, nothing to request, AMSL take-off."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink
from test_autopilot_udp import ITEMS, ORIGIN, FakeVehicle, run

from agentd.autopilot import Autopilot, dialect_for
from agentd.autopilot.dialects import PX4, Intent
from agentd.autopilot.dialects.px4 import custom_mode

QUAD = 2


def test_it_is_chosen_by_the_heartbeat_autopilot_field() -> None:
    assert dialect_for(mavlink.MAV_AUTOPILOT_PX4) is PX4 and PX4.name == "px4"


def test_modes_pack_a_main_and_a_sub_mode() -> None:
    assert custom_mode(4, 4) == 0x04040000
    assert PX4.mode_name(QUAD, 1, custom_mode(4, 4)) == "AUTO.MISSION"
    assert PX4.mode_name(QUAD, 1, custom_mode(4, 7)) == "AUTO.SUB(7)"
    assert PX4.mode_name(QUAD, 1, custom_mode(9, 0)) == "MAIN(9)"
    assert PX4.mode_name(QUAD, 1 | 128, custom_mode(6, 0)) == "OFFBOARD"
    assert PX4.mode_name(QUAD, 128, custom_mode(4, 4)) == "BASE(128)"  # custom mode not enabled
    assert PX4.set_mode_params(QUAD, Intent.LAND) == (1.0, 4.0, 6.0)
    for intent in Intent:  # PX4 has a mode for every intent, and it reads back as itself
        params = PX4.set_mode_params(QUAD, intent)
        assert params is not None
        assert PX4.intent_mode_names(QUAD, intent) == {PX4.mode_name(QUAD, 1, PX4.reported_custom_mode(params))}


def test_numbering_is_ours_and_take_off_is_above_mean_sea_level() -> None:
    assert PX4.to_vehicle_numbering(ITEMS, ORIGIN) == list(ITEMS) and PX4.seq_offset == 0
    assert PX4.from_vehicle_numbering(ITEMS) == list(ITEMS)
    assert PX4.takeoff_param7(30.0, 488.0) == 518.0
    assert PX4.streams == () and (PX4.arm_mode, PX4.start_mode) == (None, None)


def test_no_streams_are_requested_and_an_unsupported_mission_start_falls_back_to_the_mission_mode() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        await ap.upload_mission(ITEMS, timeout=1.0)
        await ap.start_mission()
        commands = [c for c, _ in v.commands]
        assert mavlink.MAV_CMD_SET_MESSAGE_INTERVAL not in commands
        assert commands == [mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
                            mavlink.MAV_CMD_MISSION_START, mavlink.MAV_CMD_DO_SET_MODE]
        assert v.commands[1][1][6] == ORIGIN.alt + 30.0  # AMSL: home (the vehicle's alt_amsl - alt) + 30 m
        assert v.commands[-1][1][:3] == (1.0, 4.0, 4.0)  # AUTO.MISSION
        await ap.wait_for(lambda t: t.mode == "AUTO.MISSION", timeout=2.0)

    run(body, unsupported=(mavlink.MAV_CMD_MISSION_START,))
