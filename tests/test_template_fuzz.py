"""Fuzzing the mission template parser: whatever comes in, the result is a Mission or a MissionError.

Three generators: arbitrary plain data, the example mission with one field replaced
by an arbitrary value, and the example file with random bytes mutated. Hypothesis
runs derandomized, so a failure reproduces.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from agentd.errors import MissionError
from agentd.model import Mission, load_mission, parse_mission

EXAMPLE = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
BASE = yaml.safe_load(EXAMPLE.read_text())
FUZZ = settings(derandomize=True, deadline=None, max_examples=300,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
    st.sampled_from([0, 1, -1, 1e308, -1e308, 1e-308, 255, 256, "", " a", "a\n", "\x00", "\u202e"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=6), st.dictionaries(st.text(max_size=12), inner, max_size=6)), max_leaves=30)


def paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every field path inside ``node`` (dict keys and list indices)."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += paths(v, (*prefix, i))
    return out


ALL_PATHS = paths(BASE)


def outcome(run: Any) -> None:
    try:
        assert isinstance(run(), Mission)
    except MissionError as e:
        assert str(e) and len(str(e)) < 20_000


@FUZZ
@given(values)
def test_arbitrary_data_gives_a_mission_error(data: Any) -> None:
    outcome(lambda: parse_mission(data, source="fuzz"))


@FUZZ
@given(st.sampled_from(ALL_PATHS), values)
def test_one_field_replaced_by_anything_gives_a_mission_or_a_mission_error(path: tuple[Any, ...], value: Any) -> None:
    data = copy.deepcopy(BASE)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    outcome(lambda: parse_mission(data, source="fuzz"))


@FUZZ
@given(st.lists(st.tuples(st.integers(min_value=0), st.integers(min_value=0, max_value=255)), min_size=1, max_size=8))
def test_mutated_file_bytes_give_a_mission_or_a_mission_error(tmp_path_factory: Any, edits: list[tuple[int, int]]) -> None:
    raw = bytearray(EXAMPLE.read_bytes())
    for where, byte in edits:
        raw[where % len(raw)] = byte
    path = tmp_path_factory.mktemp("fuzz") / "m.yaml"
    path.write_bytes(bytes(raw))
    outcome(lambda: load_mission(path))
