"""Mission files as a careless operator or an attacker writes them: bounded, every error at once, with its line.

Each malformed kind is run through the real ``gcs validate`` (and the shared loader
through ``sitl`` and ``agentd``): exit 2, no traceback, the file, line and field
named, and promptly (the bound here is generous against the shared machine's load;
bench/bench_validate.py measures the times).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from agentd.errors import MissionError, MissionErrors
from agentd.model import load_mission

EXAMPLE = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
TEXT = EXAMPLE.read_text()


def edited(old: str, new: str) -> str:
    assert old in TEXT, old
    return TEXT.replace(old, new, 1)


def line_of(text: str, needle: str) -> int:
    return 1 + text.split(needle)[0].count("\n")


def alias_bomb() -> str:
    doc = 'a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for i in range(1, 10):
        doc += f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n"
    return doc + "roi: *a9\n"


# kind -> (file bytes, what the message must contain, the line it must name or None)
CORPUS: dict[str, tuple[bytes, str, int | None]] = {
    "invalid UTF-8": (TEXT.replace("name: example", "name: caf\xe9").encode("latin-1"), "invalid UTF-8 at line 5", None),
    "alias bomb": (alias_bomb().encode(), "expands to more than", None),
    "recursive alias": (b"roi: &r [1, *r]\n", "refers to the value that contains it", None),
    "file too large": (TEXT.encode() + b"# " + b"x" * (1 << 20) + b"\n", "larger than 1024 KiB", None),
    "huge name": (edited("name: example", "name: " + "n" * 5000).encode(), "name: expected at most 128", 5),
    "t_w 1e308": (edited("t_w: 60.0", "t_w: 1e308").encode(), "t_w: expected a number > 0 and <= 3600", None),
    "roi 1e308": (edited("[600, 0], [600, 600]", "[1e308, 0], [600, 600]").encode(), "roi[1][0]: expected a number", 10),
    "v0 1e308": (edited("v0: 15.0", "v0: 1e308").encode(), "v0: expected a number > 0 and <= 100", None),
    "newline in an id": (edited("id: gate,", 'id: "ga\\nte",').encode(), "targets[0].id: expected printable text", 13),
    "NUL in an id": (edited("id: gate,", 'id: "ga\\0te",').encode(), "U+0000", 13),
    "bidi override in an id": (edited("id: gate,", 'id: "ga\\u202ete",').encode(), "RIGHT-TO-LEFT OVERRIDE", 13),
    "fuel for 100 m": (edited("capacity: 100.0", "capacity: 10.2").encode(), "fuel.capacity: expected fuel for", None),
    "round timeout 1e9": (edited("round_timeout_s: 0.2", "round_timeout_s: 1e9").encode(), "dsa.round_timeout_s", None),
    "round timeout past the epoch": (edited("round_timeout_s: 0.2", "round_timeout_s: 1.0").encode(),
                                     "to fit in epoch_s = 2 s", None),
    "huge integer": (edited("revision: 1", "revision: " + "9" * 3000).encode(), "at line 6, column 11: an integer of 3000 digits", None),
    "integer past Python's digit limit": (edited("revision: 1", "revision: " + "9" * 5000).encode(),
                                          "at line 6, column 11: an integer of 5000 digits", None),
    "too many targets": (edited("targets:\n", "targets:\n" + "  - {id: t, position: [1, 1], p_e: 0.1}\n" * 501).encode(),
                         "expected at most 500 targets", 12),
}


def gcs_validate(path: Path) -> tuple[subprocess.CompletedProcess[str], float]:
    start = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "validate", str(path)], capture_output=True, text=True,
                       timeout=60)
    return r, time.monotonic() - start


@pytest.mark.parametrize("kind", list(CORPUS))
def test_gcs_validate_refuses_each_malformed_kind_naming_file_line_and_field(tmp_path: Path, kind: str) -> None:
    data, expected, line = CORPUS[kind]
    path = tmp_path / "bad.yaml"
    path.write_bytes(data)
    r, took = gcs_validate(path)
    assert r.returncode == 2, (kind, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    assert expected in r.stderr, r.stderr
    assert f"{path}:" in r.stderr
    if line is not None:
        assert f"{path}:{line}: " in r.stderr, r.stderr
    assert len(r.stderr) < 4000, "the message must never render a huge value whole"
    assert took < 15, f"{kind}: {took:.1f} s"  # bench/bench_validate.py has the real numbers (< 2 s)


@pytest.mark.parametrize("kind", ["invalid UTF-8", "alias bomb", "bidi override in an id"])
def test_sitl_and_agentd_share_the_loader_and_refuse_the_same_files(tmp_path: Path, kind: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_bytes(CORPUS[kind][0])
    for argv in (["-m", "sitl.cli", "--id", "1", "--mission", str(path)],
                 ["-m", "agentd.cli", "--id", "1", "--mission", str(path), "--state-dir", str(tmp_path / "s")]):
        r = subprocess.run([sys.executable, *argv], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (argv, r.stderr)
        assert "Traceback" not in r.stderr and CORPUS[kind][1] in r.stderr, r.stderr


def test_every_error_is_reported_at_once_each_with_its_line(tmp_path: Path) -> None:
    text = TEXT
    for old, new in [("lat: 40.85", "lat: 140.85"), ("id: pier,", 'id: "",'), ("[420, 300]", "[420, north]"),
                     ("v0: 15.0", "v0: fast"), ("beta: 0.8", "beta: 2"), ("p: 0.3", "p: -1"), ("rank: rate", "rank: rat")]:
        text = text.replace(old, new, 1)
    text = text.replace("goal: {kind: min_eci}", "goal: {kind: min_eci}\nspeed: 3")
    path = tmp_path / "many.yaml"
    path.write_text(text)
    with pytest.raises(MissionErrors) as info:
        load_mission(path)
    found = {(p.path, p.line) for p in info.value.problems}
    assert found == {
        ("origin.lat", line_of(text, "lat: 140")),
        ("targets[2].id", line_of(text, 'id: ""')),
        ("targets[7].position[1]", line_of(text, "[420, north]")),
        ("v0", line_of(text, "v0: fast")),
        ("beta", line_of(text, "beta: 2")),
        ("dsa.p", line_of(text, "p: -1")),
        ("planner.rank", line_of(text, "rank: rat")),
        ("speed", line_of(text, "speed: 3")),
    }, str(info.value)
    lines = [p.line or 0 for p in info.value.problems]
    assert lines == sorted(lines)  # in file order
    assert str(info.value).startswith("8 problems:")
    assert isinstance(info.value, MissionError)  # every caller that handles one error handles these too


def test_a_missing_key_names_the_line_of_its_mapping(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(TEXT.replace("{id: depot,     position: [150, 320], p_e: 1.0e-3}", "{id: depot, p_e: 1.0e-3}"))
    with pytest.raises(MissionError) as info:
        load_mission(path)
    assert (info.value.path, info.value.line) == ("targets[1].position", 14)


def test_the_error_list_is_bounded(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(TEXT.replace("targets:\n", "targets:\n" + "  - {id: t, position: [1, x], p_e: 0.1}\n" * 400))
    with pytest.raises(MissionErrors) as info:
        load_mission(path)
    assert len(info.value.problems) == 50 and info.value.suppressed > 300
    assert "more problems not listed" in str(info.value)


def test_a_merge_key_still_works_and_small_aliases_are_fine(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(TEXT.replace("dsa: {p: 0.3, n_neg: 3, round_timeout_s: 0.2}",
                                 "defaults: &d {p: 0.3, n_neg: 3}\ndsa: {<<: *d, round_timeout_s: 0.2}")
                    .replace("defaults: &d", "x-ignored: &d", 1))
    with pytest.raises(MissionError, match="x-ignored: unknown key"):
        load_mission(path)  # anchors are fine, an unknown key to hold them is still unknown
    path.write_text(TEXT.replace("roi: [[0, 0], [600, 0], [600, 600], [0, 600]]",
                                 "roi: &field [[0, 0], [600, 0], [600, 600], [0, 600]]"))
    assert load_mission(path).roi[2] == (600.0, 600.0)


def test_default_round_timeout_shrinks_to_fit_a_short_epoch(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(TEXT.replace("dsa: {p: 0.3, n_neg: 3, round_timeout_s: 0.2}", "dsa: {n_neg: 4}")
                    .replace("step_s: 1.0", "step_s: 0.5").replace("epoch_s: 2.0", "epoch_s: 0.5"))
    m = load_mission(path)
    assert m.dsa.round_timeout_s == pytest.approx(0.1)
