"""The GCS's pure message builders: option parsing, zone/goal validation, revisions, the offer."""

from __future__ import annotations

from pathlib import Path

import pytest

from agentd.errors import MissionError
from agentd.model.template import load_mission, parse_mission
from gcs import messages
from gcs.errors import UsageError

EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "missions" / "example.yaml"


def test_polygon_parses_pairs_and_names_the_bad_point():
    assert messages.parse_polygon("0,0  10,0 10,5.5") == [[0.0, 0.0], [10.0, 0.0], [10.0, 5.5]]
    with pytest.raises(UsageError, match=r"--polygon: point 2 '10;0'"):
        messages.parse_polygon("0,0 10;0 10,5")
    with pytest.raises(UsageError, match="at least 3 points"):
        messages.parse_polygon("0,0 1,1")
    with pytest.raises(UsageError, match="finite"):
        messages.parse_polygon("0,0 1,inf 1,0")


def test_vehicle_is_an_id_or_all():
    assert messages.parse_vehicle("all") == "all"
    assert messages.parse_vehicle("7") == 7
    for bad in ("0", "256", "two", "-1"):
        with pytest.raises(UsageError, match="--vehicle"):
            messages.parse_vehicle(bad)


def test_zones_are_validated_as_the_vehicles_will():
    assert messages.nfz_args("crane", "0,0 10,0 10,10") == {"id": "crane", "polygon": [[0, 0], [10, 0], [10, 10]]}
    assert messages.threat_args("crowd", "0,0 10,0 10,10", 0.5)["penalty"] == 0.5
    with pytest.raises(MissionError, match=r"nfz add: polygon: .*non-self-intersecting"):
        messages.nfz_args("bow", "0,0 10,10 10,0 0,10")
    with pytest.raises(MissionError, match=r"threat add: penalty: .*>= 0"):
        messages.threat_args("crowd", "0,0 10,0 10,10", -1.0)


def test_goal_weights_only_for_weighted():
    assert messages.goal_args("min_time") == {"kind": "min_time"}
    assert messages.goal_args("weighted", w_time=2.0) == {"kind": "weighted", "w_eci": 1.0, "w_time": 2.0, "w_threat": 0.0}
    with pytest.raises(UsageError, match="--w-threat: weights apply only"):
        messages.goal_args("min_eci", w_threat=1.0)
    with pytest.raises(UsageError, match="at least one weight > 0"):
        messages.goal_args("weighted", w_eci=0.0)
    with pytest.raises(UsageError, match="one of min_eci"):
        messages.goal_args("fastest")


def test_revision_is_explicit_or_the_clock_in_ms_never_below_the_file():
    m = load_mission(EXAMPLE)
    assert messages.mission_revision(m, None, 1_700_000_000.1234) == 1_700_000_000_123
    assert messages.mission_revision(m, 5, 1_700_000_000.0) == 5
    assert messages.mission_revision(m, None, 0.0005) == m.revision  # a clock at the epoch: the file's wins
    with pytest.raises(UsageError, match="--revision"):
        messages.mission_revision(m, -1, 0.0)


def test_offer_carries_the_revision_inside_the_template_too():
    m = load_mission(EXAMPLE)
    offer = messages.mission_offer(m, 42, 1.5, "demo")
    assert offer.revision == 42 and offer.mission["revision"] == 42 and offer.issued_at == 1.5
    again = parse_mission(offer.mission, source="offer")
    assert again.targets == m.targets and again.revision == 42


def test_command_revision_is_ms_and_kind_checked():
    c = messages.command("rtl", "all", {}, 1_700_000_000.5, "demo")
    assert c.revision == 1_700_000_000_500 and c.target_vehicle == "all"
    with pytest.raises(MissionError, match="kind must be one of"):
        messages.command("land", 1, {}, 1.0, "demo")


def test_mission_revision_binding_is_the_current_one_any_or_a_number():
    assert messages.parse_mission_revision(None) is None  # look up the fleet's current revision
    assert messages.parse_mission_revision("any") == "any"
    assert messages.parse_mission_revision("42") == 42 and messages.parse_mission_revision(0) == 0
    for bad in ("-1", "x", "4.5", ""):
        with pytest.raises(UsageError, match="--mission-revision: expected a mission revision .* or 'any'"):
            messages.parse_mission_revision(bad)


def test_the_current_revision_is_the_highest_any_vehicle_flies():
    assert messages.current_revision([{"revision": 5}, {"revision": 7}, {"revision": None}, {}]) == 7
    assert messages.current_revision([{"revision": None}, {"revision": True}, {"revision": "9"}, {}]) is None
    assert messages.current_revision([]) is None
    assert messages.current_revision([{"mission": None, "revision": 0}, {"mission": "m", "revision": 2}]) == 2
