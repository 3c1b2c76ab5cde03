"""Separate altitude layers: vehicle i flies altitude_m + its index in the vehicles list × altitude_step_m."""

from __future__ import annotations

from pathlib import Path

import pytest

from agentd.errors import MissionError
from agentd.model.template import load_mission, mission_to_dict, parse_mission

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"


def test_each_vehicle_has_its_own_layer_by_index_in_the_vehicles_list() -> None:
    m = load_mission(MISSION)
    ids = [v.id for v in m.vehicles]
    assert m.altitude_step_m == 5.0  # the default
    assert [m.altitude_of(v) for v in ids] == [m.altitude_m + 5.0 * i for i in range(len(ids))]
    assert len({m.altitude_of(v) for v in ids}) == len(ids)


def test_the_step_is_read_bounded_and_survives_a_round_trip() -> None:
    d = mission_to_dict(load_mission(MISSION))
    d["altitude_step_m"] = 12.5
    m = parse_mission(d, source="t")
    assert m.altitude_of(m.vehicles[1].id) == m.altitude_m + 12.5
    assert parse_mission(mission_to_dict(m), source="t").altitude_step_m == 12.5
    d["altitude_step_m"] = 0
    assert len({parse_mission(d, source="t").altitude_of(v.id) for v in m.vehicles}) == 1  # one layer, if asked
    for bad in (-1, 500, "5", True):
        d["altitude_step_m"] = bad
        with pytest.raises(MissionError, match="altitude_step_m"):
            parse_mission(d, source="t")
