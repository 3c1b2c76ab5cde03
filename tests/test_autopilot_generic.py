"""The generic dialect: an autopilot of no known family gets standard commands only, no mode fallbacks."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_autopilot_udp import ITEMS, ORIGIN, FakeVehicle, run

from agentd.autopilot import DIALECTS, Autopilot, CommandError, dialect_for
from agentd.autopilot.dialects import GENERIC, Intent, dialect_named
from agentd.autopilot.modes import Flavour


def test_unknown_autopilots_are_generic_and_dialects_do_not_overlap() -> None:
    assert dialect_for(mavlink.MAV_AUTOPILOT_GENERIC) is GENERIC and dialect_for(200) is GENERIC
    claimed = [a for d in DIALECTS for a in d.autopilots]
    assert len(claimed) == len(set(claimed)) and GENERIC.autopilots == frozenset()
    names = [d.name for d in (*DIALECTS, GENERIC)]
    assert len(names) == len(set(names))
    assert all(dialect_named(n).name == n and Flavour(n).value == n for n in names)  # one Flavour per dialect
    with pytest.raises(KeyError):
        dialect_named("paparazzi")


def test_no_custom_modes_no_home_item_take_off_above_mean_sea_level() -> None:
    assert all(GENERIC.set_mode_params(2, i) is None and GENERIC.intent_mode_names(2, i) == frozenset() for i in Intent)
    assert GENERIC.mode_name(2, 1, 4) == "BASE(1)"
    assert GENERIC.to_vehicle_numbering(ITEMS, ORIGIN) == list(ITEMS) and GENERIC.seq_offset == 0
    assert GENERIC.takeoff_param7(30.0, 100.0) == 130.0


def test_hold_pauses_and_unsupported_commands_are_errors_not_mode_changes() -> None:
    async def body(ap: Autopilot, v: FakeVehicle) -> None:
        assert ap.flavour is Flavour.GENERIC
        await ap.hold()
        assert v.commands[-1] == (mavlink.MAV_CMD_DO_PAUSE_CONTINUE, (0.0, 0, 0, 0, 0, 0, 0))
        with pytest.raises(CommandError) as err:
            await ap.return_to_launch()
        assert err.value.command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
        await ap.upload_mission(ITEMS, timeout=1.0)
        assert len(v.mission) == len(ITEMS)
        with pytest.raises(CommandError):
            await ap.start_mission()
        assert mavlink.MAV_CMD_DO_SET_MODE not in [c for c, _ in v.commands]
        assert mavlink.MAV_CMD_SET_MESSAGE_INTERVAL not in [c for c, _ in v.commands]

    run(body, autopilot=mavlink.MAV_AUTOPILOT_GENERIC,
        unsupported=(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_MISSION_START))
