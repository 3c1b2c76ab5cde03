"""Mission template: every validation rule names the file, the field path and what was expected."""

from __future__ import annotations

import base64
import copy
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import yaml

from agentd.errors import MissionError, UnreachableError
from agentd.model import Goal, Mission, load_mission, mission_to_dict, parse_mission, parse_no_fly_zone

MISSIONS = Path(__file__).resolve().parent.parent / "deploy" / "missions"


def base() -> dict[str, Any]:
    """A small valid mission that exercises every section."""
    return {
        "name": "unit",
        "origin": {"lat": 45.0, "lon": 9.0},
        "roi": [[0, 0], [100, 0], [100, 100], [0, 100]],
        "targets": [
            {"id": "a", "position": [10, 80], "p_e": 1.0e-3},
            {"id": "b", "position": [90, 80], "p_e": [[0, 1.0e-3], [10, 2.0e-3]], "cost": {"kind": "linear", "c": 2}},
        ],
        "no_fly_zones": [{"id": "z", "polygon": [[40, 40], [60, 40], [60, 60], [40, 60]]}],
        "nfz_margin_m": 5,
        "threats": [{"id": "h", "polygon": [[70, 0], [100, 0], [100, 30], [70, 30]], "penalty": 2}],
        "vehicles": [{"id": 1, "home": [5, 5]}, {"id": 2, "home": [10, 5]}],
        "v0": 2.0,
    }


Edit = Callable[[dict[str, Any]], None]


def reject(tmp_path: Path, edit: Edit, error: type[MissionError] = MissionError) -> MissionError:
    """Write the base mission changed by ``edit`` to a file, load it, return the error it raises."""
    data = base()
    edit(data)
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(error) as info:
        load_mission(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value)
    return info.value


def check(tmp_path: Path, edit: Edit, path: str, expected: str, error: type[MissionError] = MissionError) -> None:
    e = reject(tmp_path, edit, error)
    assert e.path == path, str(e)
    assert expected in e.detail, str(e)
    assert f": {path}: " in str(e)


def put(dotted: str, value: object) -> Edit:
    """An edit that sets ``a.b[1].c`` style fields."""

    def edit(d: dict[str, Any]) -> None:
        parts = dotted.replace("[", ".").replace("]", "").split(".")
        node: Any = d
        for p in parts[:-1]:
            node = node[int(p)] if p.isdigit() else node.setdefault(p, {})
        last = parts[-1]
        node[int(last) if last.isdigit() else last] = value

    return edit


def drop(dotted: str) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        *head, last = dotted.split(".")
        node: Any = d
        for p in head:
            node = node[p]
        del node[last]

    return edit


def test_the_base_mission_is_valid() -> None:
    m = parse_mission(base(), source="base")
    assert isinstance(m, Mission) and m.t_w == 60 and m.epoch_s == 1 and m.t_obs == 1 and m.revision == 0


# -- reading the file ---------------------------------------------------------------


def test_missing_file_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="cannot read") as info:
        load_mission(tmp_path / "nope.yaml")
    assert info.value.source == str(tmp_path / "nope.yaml")


def test_yaml_syntax_error_names_the_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nroi: [[0, 0], [1, 0]\n")
    with pytest.raises(MissionError, match=r"invalid YAML at line \d+") as info:
        load_mission(path)
    assert info.value.source == str(path)


def test_duplicate_yaml_key_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text(yaml.safe_dump(base()) + "v0: 3.0\n")
    with pytest.raises(MissionError, match="duplicate key 'v0'") as info:
        load_mission(path)
    assert info.value.source == str(path)


def test_exponent_without_a_dot_reads_as_a_number(tmp_path: Path) -> None:
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(base()).replace("0.001", "1e-3"))
    assert "1e-3" in path.read_text()
    assert load_mission(path).targets[0].p_e.values == (1e-3,)


def test_top_level_must_be_a_mapping(tmp_path: Path) -> None:
    path = tmp_path / "list.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(MissionError, match="expected a mapping, got list"):
        load_mission(path)


# -- structure and types ------------------------------------------------------------


@pytest.mark.parametrize("field", ["name", "origin", "roi", "targets", "vehicles", "v0"])
def test_missing_required_field(tmp_path: Path, field: str) -> None:
    check(tmp_path, drop(field), field, "required field is missing")


def test_missing_nested_required_fields(tmp_path: Path) -> None:
    check(tmp_path, drop("origin.lat"), "origin.lat", "required field is missing")
    check(tmp_path, lambda d: d["targets"][1].pop("p_e"), "targets[1].p_e", "required field is missing")


def test_unknown_keys_at_every_level(tmp_path: Path) -> None:
    check(tmp_path, put("speed", 3), "speed", "unknown key")
    check(tmp_path, put("targets[1].cost.kidn", "linear"), "targets[1].cost.kidn", "did you mean 'kind'")
    check(tmp_path, put("dsa.nneg", 2), "dsa.nneg", "expected one of: p, n_neg, round_timeout_s")
    check(tmp_path, put("vehicles[0].speed", 2), "vehicles[0].speed", "unknown key")


def test_wrong_types(tmp_path: Path) -> None:
    check(tmp_path, put("v0", True), "v0", "expected a number, got boolean True")
    check(tmp_path, put("name", 5), "name", "expected a string")
    check(tmp_path, put("targets[0].position", "north"), "targets[0].position", "expected a point [x, y]")
    check(tmp_path, put("targets[0].position", [1, 2, 3]), "targets[0].position", "expected a point [x, y]")
    check(tmp_path, put("targets[0].id", 7), "targets[0].id", 'quote it, e.g. id: "1"')
    check(tmp_path, put("vehicles[1].id", 2.0), "vehicles[1].id", "expected an integer")
    check(tmp_path, put("targets", {"a": 1}), "targets", "expected a list")
    check(tmp_path, put("dsa", [1]), "dsa", "expected a mapping")



def test_quoted_number_is_a_string(tmp_path: Path) -> None:
    path = tmp_path / "quoted.yaml"
    path.write_text(yaml.safe_dump(base()).replace("p_e: 0.001", "p_e: '1e-3'", 1))
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert info.value.path == "targets[0].p_e" and "remove the quotes" in info.value.detail


def test_at_least_one_target_and_vehicle(tmp_path: Path) -> None:
    check(tmp_path, put("targets", []), "targets", "expected at least 1 target")
    check(tmp_path, put("vehicles", []), "vehicles", "expected at least 1 vehicle")


def test_duplicate_ids(tmp_path: Path) -> None:
    used = "unique target id, 'a' is already used by targets[0].id"
    check(tmp_path, put("targets[1].id", "a"), "targets[1].id", used)
    check(tmp_path, put("vehicles[1].id", 1), "vehicles[1].id", "unique vehicle id")
    check(tmp_path, put("threats[0].id", "z"), "threats[0].id", "'z' is already used by no_fly_zones[0].id")


def test_non_finite_numbers(tmp_path: Path) -> None:
    check(tmp_path, put("v0", math.inf), "v0", "expected a finite number")
    check(tmp_path, put("targets[0].position", [math.nan, 3]), "targets[0].position[0]", "finite")


def test_vehicle_id_is_a_mavlink_system_id(tmp_path: Path) -> None:
    check(tmp_path, put("vehicles[0].id", 0), "vehicles[0].id", "expected an integer >= 1 and <= 255")


# -- ranges -----------------------------------------------------------------------


@pytest.mark.parametrize("field", ["v0", "step_s", "t_w", "epoch_s", "dsa.round_timeout_s", "altitude_m"])
@pytest.mark.parametrize("value", [0, -1.0])
def test_must_be_positive(tmp_path: Path, field: str, value: float) -> None:
    check(tmp_path, put(field, value), field, "> 0")


def test_beta_in_zero_one(tmp_path: Path) -> None:
    check(tmp_path, put("beta", 0), "beta", "expected a number > 0 and <= 1")
    check(tmp_path, put("beta", 1.5), "beta", "expected a number > 0 and <= 1")
    d = base()
    d["beta"] = 1
    assert parse_mission(d, source="x").beta == 1.0


def test_dsa_p_and_n_neg(tmp_path: Path) -> None:
    check(tmp_path, put("dsa.p", 1.2), "dsa.p", ">= 0 and <= 1")
    check(tmp_path, put("dsa.p", -0.1), "dsa.p", ">= 0 and <= 1")
    check(tmp_path, put("dsa.n_neg", 0), "dsa.n_neg", "expected an integer >= 1")


def test_planner_rank(tmp_path: Path) -> None:
    from agentd.model.mission import Rank

    assert parse_mission(base(), source="x").planner.rank is Rank.TOTAL  # the paper's, unless asked
    d = base()
    d["planner"] = {"rank": "rate"}
    assert parse_mission(d, source="x").planner.rank is Rank.RATE
    check(tmp_path, put("planner.rank", "fastest"), "planner.rank", "total, rate")
    check(tmp_path, put("planner.depth", 3), "planner.depth", "unknown key; expected one of: rank")


def test_times_are_whole_steps(tmp_path: Path) -> None:
    for field in ("t_obs", "t_w", "epoch_s"):
        check(tmp_path, lambda d, f=field: d.update({"step_s": 0.5, f: 1.25}), field, "multiple of step_s = 0.5 s")
    check(tmp_path, put("t_obs", -1), "t_obs", ">= 0")
    check(tmp_path, lambda d: d.update(epoch_s=10, t_w=5), "t_w", "at least one epoch long")


def test_event_rates(tmp_path: Path) -> None:
    check(tmp_path, put("targets[0].p_e", -1.0e-3), "targets[0].p_e", ">= 0")
    check(tmp_path, put("targets[0].p_e", 1.5), "targets[0].p_e", "<= 1")  # a per-step probability
    check(tmp_path, put("targets[1].p_e", [[5, 1.0e-3]]), "targets[1].p_e[0][0]", "start at 0")
    check(tmp_path, put("targets[1].p_e", [[0, 1.0e-3], [0, 2.0e-3]]), "targets[1].p_e[1][0]", "increase strictly")
    check(tmp_path, put("targets[1].p_e", [[0, 1.0e-3], [2.5, 2.0e-3]]), "targets[1].p_e[1][0]", "multiple of step_s")
    check(tmp_path, put("targets[1].p_e", [[0, 1.0e-3, 4]]), "targets[1].p_e[0]", "[start_s, value]")
    check(tmp_path, put("targets[1].p_e", []), "targets[1].p_e", "at least 1")


def test_cost_model(tmp_path: Path) -> None:
    check(tmp_path, put("targets[1].cost.kind", "square"), "targets[1].cost.kind", "expected one of constant, linear")
    check(tmp_path, put("targets[1].cost.c", 0), "targets[1].cost.c", "> 0")


def test_origin_ranges(tmp_path: Path) -> None:
    check(tmp_path, put("origin.lat", 91), "origin.lat", ">= -90 and <= 90")
    check(tmp_path, put("origin.lon", -181), "origin.lon", ">= -180 and <= 180")


def test_threat_penalty_not_negative(tmp_path: Path) -> None:
    check(tmp_path, put("threats[0].penalty", -0.5), "threats[0].penalty", ">= 0")


def test_fuel_not_negative(tmp_path: Path) -> None:
    for field in ("capacity", "burn_per_m", "f_min"):
        check(tmp_path, put(f"fuel.{field}", -1), f"fuel.{field}", ">= 0")
    check(tmp_path, put("fuel.f_min", 200), "fuel.f_min", "no larger than fuel.capacity")


def test_margin_not_negative(tmp_path: Path) -> None:
    check(tmp_path, put("nfz_margin_m", -1), "nfz_margin_m", ">= 0")


def test_goal(tmp_path: Path) -> None:
    check(tmp_path, put("goal.kind", "max_fun"), "goal.kind", "min_eci, min_time, min_threat, weighted")
    check(tmp_path, put("goal", {"kind": "min_eci", "w_time": 1}), "goal.w_time", "only to kind: weighted")
    check(tmp_path, put("goal", {"kind": "weighted", "w_eci": 0}), "goal", "at least one weight > 0")
    d = base()
    d["goal"] = {"kind": "weighted", "w_time": 0.5}
    goal = parse_mission(d, source="x").goal
    assert goal.kind is Goal.WEIGHTED and (goal.w_eci, goal.w_time, goal.w_threat) == (1.0, 0.5, 0.0)


# -- polygons and placement ---------------------------------------------------------


def test_polygons_need_three_points(tmp_path: Path) -> None:
    check(tmp_path, put("roi", [[0, 0], [100, 0]]), "roi", "at least 3 points, got 2")
    closed = [[40, 40], [60, 40], [40, 40]]  # a repeated closing point does not count
    check(tmp_path, put("no_fly_zones[0].polygon", closed), "no_fly_zones[0].polygon", "at least 3 points, got 2")


def test_self_intersecting_polygons(tmp_path: Path) -> None:
    bowtie = [[70, 0], [100, 30], [100, 0], [70, 30]]
    why = "non-self-intersecting) polygon: Self-intersection"
    check(tmp_path, put("threats[0].polygon", bowtie), "threats[0].polygon", why)
    check(tmp_path, put("roi", [[0, 0], [50, 0], [100, 0]]), "roi", "collinear")
    check(tmp_path, put("roi", [[0, 0], [100, 0], [100, 0], [0, 100]]), "roi[2]", "repeats the previous point")


def test_roi_holes(tmp_path: Path) -> None:
    check(tmp_path, put("roi_holes", [[[90, 90], [120, 90], [120, 120]]]), "roi_holes[0]", "inside the roi")
    overlapping = [[[10, 10], [30, 10], [30, 30], [10, 30]], [[20, 20], [35, 20], [35, 35], [20, 35]]]
    check(tmp_path, put("roi_holes", overlapping), "roi_holes", "neither overlap")


def test_target_outside_the_roi(tmp_path: Path) -> None:
    check(tmp_path, put("targets[1].position", [150, 50]), "targets[1].position", "[150.0, 50.0] is outside the roi")


def test_home_outside_the_roi(tmp_path: Path) -> None:
    check(tmp_path, put("vehicles[1].home", [-1, 5]), "vehicles[1].home", "outside the roi")


def test_target_in_a_hole(tmp_path: Path) -> None:
    hole = [[5, 70], [20, 70], [20, 90], [5, 90]]
    check(tmp_path, put("roi_holes", [hole]), "targets[0].position", "inside roi_holes[0]")


def test_target_inside_a_no_fly_zone(tmp_path: Path) -> None:
    check(tmp_path, put("targets[0].position", [50, 50]), "targets[0].position", "inside no-fly zone 'z'")


def test_target_within_the_safety_margin(tmp_path: Path) -> None:
    why = "3 m from no-fly zone 'z', inside its 5 m safety margin"
    check(tmp_path, put("targets[0].position", [63, 50]), "targets[0].position", why)
    d = base()
    d["targets"][0]["position"] = [65, 50]  # exactly on the margin is allowed
    assert parse_mission(d, source="x").targets[0].position == (65.0, 50.0)


def test_target_enclosed_by_no_fly_zones_is_unreachable(tmp_path: Path) -> None:
    ring = [
        {"id": "s", "polygon": [[30, 30], [70, 30], [70, 33], [30, 33]]},
        {"id": "n", "polygon": [[30, 67], [70, 67], [70, 70], [30, 70]]},
        {"id": "w", "polygon": [[30, 30], [33, 30], [33, 70], [30, 70]]},
        {"id": "e", "polygon": [[67, 30], [70, 30], [70, 70], [67, 70]]},
    ]

    def edit(d: dict[str, Any]) -> None:
        d.update(no_fly_zones=ring, nfz_margin_m=1)
        d["targets"][1]["position"] = [50, 50]

    e = reject(tmp_path, edit, UnreachableError)
    assert e.path == "targets[1].position" and "cannot be reached from vehicles[0].home" in e.detail


def test_zones_touching_the_roi_edge_can_cut_a_home_off(tmp_path: Path) -> None:
    wall = {"id": "wall", "polygon": [[0, 45], [100, 45], [100, 55], [0, 55]]}
    check(tmp_path, put("no_fly_zones", [wall]), "targets[0].position", "cannot be reached", UnreachableError)


# -- round trip and the shipped missions --------------------------------------------


def test_round_trip_through_plain_data_and_yaml(tmp_path: Path) -> None:
    d = base()
    d.update(roi_holes=[[[10, 30], [20, 30], [20, 40]]], goal={"kind": "weighted", "w_threat": 2.0}, revision=7)
    m = parse_mission(d, source="x")
    assert parse_mission(mission_to_dict(m), source="again") == m
    path = tmp_path / "dumped.yaml"
    path.write_text(yaml.safe_dump(mission_to_dict(m)))
    assert load_mission(path) == m
    assert parse_mission(copy.deepcopy(mission_to_dict(m)), source="copy") == m


@pytest.mark.parametrize("name", ["example.yaml", "paper-5.3.yaml"])
def test_shipped_missions_load_and_round_trip(name: str) -> None:
    m = load_mission(MISSIONS / name)
    assert parse_mission(mission_to_dict(m), source=name) == m


def test_example_mission_is_the_demo_shape() -> None:
    m = load_mission(MISSIONS / "example.yaml")
    assert len(m.targets) == 8 and len(m.vehicles) == 4 and len(m.no_fly_zones) == 1 and len(m.threats) == 1
    assert m.v0 == 15 and m.step_s == 1 and m.t_w == 60


def test_paper_mission_is_the_seeded_draw() -> None:
    m = load_mission(MISSIONS / "paper-5.3.yaml")
    draw = np.random.default_rng(0).uniform(0, 40, size=(20, 2))
    assert np.allclose([t.position for t in m.targets], draw, atol=5e-4)
    assert {v.home for v in m.vehicles} == {(20.0, 20.0)} and len(m.vehicles) == 4
    assert all(t.p_e.values == (1e-4,) and t.cost.kind == "constant" and t.cost.c == 1 for t in m.targets)
    assert (m.v0, m.step_s, m.t_obs, m.t_w, m.beta, m.dsa.p, m.dsa.n_neg) == (1, 1, 1, 60, 0.8, 0.3, 3)
    assert m.no_fly_zones == () and m.threats == () and m.fuel.burn_per_m == 0


def test_single_zone_parser_for_gcs_commands() -> None:
    z = parse_no_fly_zone({"id": "new", "polygon": [[0, 0], [1, 0], [1, 1]]}, source="gcs/cmd", path="zone")
    assert z.id == "new" and len(z.polygon) == 3
    with pytest.raises(MissionError) as info:
        parse_no_fly_zone({"id": "new"}, source="gcs/cmd", path="zone")
    assert (info.value.source, info.value.path) == ("gcs/cmd", "zone.polygon")


# -- vehicle keys (docs/PROTOCOL.md, "Vehicle identity") -------------------------------------------------------


def _key(seed: int) -> str:
    return "ed25519:" + base64.b64encode(bytes([seed]) * 32).decode()


def keyed(*seeds: int) -> Edit:
    def edit(d: dict[str, Any]) -> None:
        for v, seed in zip(d["vehicles"], seeds):
            v["key"] = _key(seed)

    return edit


def test_vehicle_keys_are_listed_for_all_and_round_trip(tmp_path: Path) -> None:
    data = base()
    keyed(1, 2)(data)
    m = parse_mission(data, source="keyed")
    assert m.vehicle_keys() == {1: bytes([1]) * 32, 2: bytes([2]) * 32}
    assert parse_mission(mission_to_dict(m), source="again") == m
    assert mission_to_dict(m)["vehicles"][0]["key"] == _key(1)
    assert parse_mission(base(), source="plain").vehicle_keys() == {}  # none listed: peer messages go unsigned
    assert "key" not in mission_to_dict(parse_mission(base(), source="plain"))["vehicles"][0]


def test_malformed_vehicle_keys(tmp_path: Path) -> None:
    form = "expected 'ed25519:<base64 of the 32-byte public key>'"
    check(tmp_path, lambda d: (keyed(1, 2)(d), d["vehicles"][1].update(key="rsa:AAAA")), "vehicles[1].key", form)
    check(tmp_path, lambda d: (keyed(1, 2)(d), d["vehicles"][0].update(key=_key(1)[8:])), "vehicles[0].key", form)
    check(tmp_path, lambda d: (keyed(1, 2)(d), d["vehicles"][0].update(key="ed25519:not base64!")), "vehicles[0].key",
          "expected base64 after 'ed25519:'")
    short_key = "ed25519:" + base64.b64encode(bytes(31)).decode()
    check(tmp_path, lambda d: (keyed(1, 2)(d), d["vehicles"][0].update(key=short_key)), "vehicles[0].key",
          "expected a 32-byte Ed25519 public key, got 31 bytes")
    check(tmp_path, lambda d: (keyed(1, 2)(d), d["vehicles"][0].update(key=12)), "vehicles[0].key", "expected a string")


def test_vehicle_keys_for_every_vehicle_or_none_and_each_its_own(tmp_path: Path) -> None:
    e = reject(tmp_path, keyed(1))  # vehicle 2 lists none: it could be anyone
    assert e.path == "vehicles[1].key" and e.line is not None, str(e)
    assert "expected a key for every vehicle or for none: 1 of 2 list one, vehicle 2 does not" in e.detail
    check(tmp_path, keyed(3, 3), "vehicles[1].key", "expected a key of its own, vehicle 1 (vehicles[0]) lists the same")
