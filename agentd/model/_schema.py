"""Strict readers for plain data (YAML or msgpack) that collect every failure.

Every reader takes the value and its field path (``targets[3].position``) and
either returns a clean Python value or records a ``MissionError`` naming the
source, the line (when the data came from a file), the path and what was
expected, then stops reading that field (``_Skip``). ``Reader.run`` reads a whole
document that way and raises all the recorded errors at once.
"""

from __future__ import annotations

import difflib
import math
import reprlib
import unicodedata
from collections.abc import Callable, Collection, Mapping
from typing import Any, NoReturn, TypeVar

from shapely.geometry import Polygon as ShapelyPolygon
from shapely.validation import explain_validity

from agentd.errors import MissionError, mission_errors
from agentd.model.bounds import MAX_COORD_M, MAX_ID_CHARS, MAX_NAME_CHARS, MAX_POLYGON_POINTS  # noqa: F401
from agentd.model.mission import Point, Polygon

T = TypeVar("T")
MAX_ERRORS = 50  # listed; the rest are counted
# Unicode categories refused in ids and names: controls (newline, NUL, ESC), format characters
# (bidi overrides, zero-width joiners), line/paragraph separators, surrogates, private and unassigned
_REFUSED_CATEGORIES = {"Cc", "Cf", "Zl", "Zp", "Cs", "Co", "Cn"}

_repr = reprlib.Repr()
_repr.maxstring = _repr.maxother = 40
_repr.maxlist = _repr.maxtuple = _repr.maxdict = 4
_repr.maxlevel = 2


def join(path: str, key: str | int) -> str:
    """The field path of ``key`` inside ``path``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def short(value: object) -> str:
    """A bounded rendering of any value, however large or deeply nested (never the whole of a bomb)."""
    return _repr.repr(value)


def describe(value: object) -> str:
    """A short, readable rendering of an offending value and its type."""
    kind = {bool: "boolean", int: "integer", float: "number", str: "string", list: "list", dict: "mapping"}
    name = "null" if value is None else kind.get(type(value), type(value).__name__)
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**40:
        return f"{name} of {value.bit_length()} bits"  # str() of a huge int is slow, and refused past 4300 digits
    return f"{name} {short(value)}"


def _numeric(text: str) -> bool:
    if len(text) > 100:
        return False
    try:
        float(text)
    except ValueError:
        return False
    return True


class _Skip(Exception):
    """The field being read failed; its error is recorded and reading goes on elsewhere."""


class Reader:
    """Reads one document, remembering its source for every error it raises."""

    def __init__(self, source: str, lines: Mapping[str, int] | None = None) -> None:
        self.source = source
        self.lines = lines or {}
        self.errors: list[MissionError] = []
        self.suppressed = 0

    def line_of(self, path: str) -> int | None:
        """The line of ``path`` or of its nearest ancestor present in the file (a missing key: its mapping)."""
        while path not in self.lines and path:
            cut = max(path.rfind("."), path.rfind("["))
            path = path[: max(cut, 0)]
        return self.lines.get(path)

    def fail(self, path: str, message: str, error: type[MissionError] = MissionError) -> NoReturn:
        """Record that ``path`` is wrong and stop reading it."""
        if len(self.errors) < MAX_ERRORS:
            self.errors.append(error(message, source=self.source, path=path, line=self.line_of(path)))
        else:
            self.suppressed += 1
        raise _Skip

    def guard(self, read: Callable[[], T], default: T) -> T:
        """``read()``, or ``default`` when it failed (its error is recorded)."""
        try:
            return read()
        except _Skip:
            return default

    def need(self, *values: object) -> None:
        """Stop reading this item if one of its fields failed (was read as None)."""
        if any(v is None for v in values):
            raise _Skip

    @property
    def failed(self) -> bool:
        return bool(self.errors) or self.suppressed > 0

    def run(self, read: Callable[[], T]) -> T:
        """``read()`` a whole document; raise every recorded error at once if any."""
        try:
            value = read()
        except _Skip:
            pass
        self.check()
        return value

    def check(self) -> None:
        """Raise the recorded errors, in file order: one as itself, several as ``MissionErrors``."""
        if not self.failed:
            return
        raise mission_errors(sorted(self.errors, key=lambda e: e.line or 0), suppressed=self.suppressed)

    def mapping(
        self, value: object, path: str, *, required: Collection[str] = (), optional: Collection[str] = ()
    ) -> dict[str, Any]:
        """A mapping with string keys, every required key and no unknown one."""
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {describe(value)}")
        allowed = [*required, *optional]
        bad = False
        for key in value:
            if not isinstance(key, str):
                bad = True
                self.guard(lambda: self.fail(path, f"keys must be strings, got {describe(key)}"), None)
            elif key not in allowed:
                bad = True
                close = difflib.get_close_matches(key[:100], allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                plain = len(key) <= MAX_ID_CHARS and key.isprintable()  # else name it in the message, bounded
                where, what = (join(path, key), "unknown key") if plain else (path, f"unknown key {short(key)}")
                self.guard(lambda: self.fail(where, f"{what}{hint}; expected one of: {', '.join(allowed)}"), None)
        missing = False
        for key in required:
            if key not in value:
                missing = True
                self.guard(lambda: self.fail(join(path, key), "required field is missing"), None)
        if missing:
            raise _Skip
        # unknown keys are recorded and left out, so the known ones are still checked
        return {k: v for k, v in value.items() if k in allowed} if bad else dict(value)

    def sequence(
        self, value: object, path: str, *, min_len: int = 0, max_len: int = 10_000, what: str = "item"
    ) -> list[Any]:
        """A list (YAML sequence) of ``min_len`` to ``max_len`` items."""
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"expected a list, got {describe(value)}")
        if len(value) < min_len:
            self.fail(path, f"expected at least {min_len} {what}{'s' if min_len != 1 else ''}, got {len(value)}")
        if len(value) > max_len:
            self.fail(path, f"expected at most {max_len} {what}s, got {len(value)}")
        return list(value)

    def number(
        self,
        value: object,
        path: str,
        *,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
        high_open: bool = False,
    ) -> float:
        """A finite real number (a boolean is not one) within the given bounds."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            hint = " (remove the quotes?)" if isinstance(value, str) and _numeric(value) else ""
            self.fail(path, f"expected a number, got {describe(value)}{hint}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(path, f"expected a finite number, got {short(value)}")
        too_low = low is not None and (x <= low if low_open else x < low)
        too_high = high is not None and (x >= high if high_open else x > high)
        if too_low or too_high:
            lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
            hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
            self.fail(path, f"expected a number {' and '.join(s for s in (lo, hi) if s)}, got {x:g}")
        return x

    def integer(self, value: object, path: str, *, low: int | None = None, high: int | None = None) -> int:
        """A whole number (not a boolean, not 1.0) within ``[low, high]``."""
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"expected an integer, got {describe(value)}")
        if (low is not None and value < low) or (high is not None and value > high):
            bounds = " and ".join(s for s in (low is not None and f">= {low}", high is not None and f"<= {high}") if s)
            got = value if abs(value) < 10**40 else f"an integer of {value.bit_length()} bits"
            self.fail(path, f"expected an integer {bounds}, got {got}")
        return value

    def string(self, value: object, path: str, *, max_len: int = MAX_ID_CHARS) -> str:
        """A non-empty string of at most ``max_len`` printable characters, without surrounding whitespace."""
        if not isinstance(value, str):
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            hint = ' (quote it, e.g. id: "1")' if numeric else ""
            self.fail(path, f"expected a string, got {describe(value)}{hint}")
        if len(value) > max_len:
            self.fail(path, f"expected at most {max_len} characters, got {len(value)}: {short(value)}")
        for i, ch in enumerate(value):
            if unicodedata.category(ch) in _REFUSED_CATEGORIES:
                name = unicodedata.name(ch, "a control character")
                self.fail(path, f"expected printable text, got U+{ord(ch):04X} ({name}) at character {i + 1}: "
                          f"{short(value)}")
        if not value or value != value.strip():
            self.fail(path, f"expected a non-empty string without surrounding spaces, got {short(value)}")
        return value

    def each(self, items: list[Any], path: str, read: Callable[[Any, str], T]) -> list[T]:
        """``read(item, path[i])`` for every item, recording every failure; skip the list if any failed."""
        out: list[T] = []
        ok = True
        for i, item in enumerate(items):
            try:
                out.append(read(item, join(path, i)))
            except _Skip:
                ok = False
        if not ok:
            raise _Skip
        return out

    def choice(self, value: object, path: str, choices: Collection[str]) -> str:
        """One of a fixed set of strings."""
        if not isinstance(value, str) or value not in choices:
            self.fail(path, f"expected one of {', '.join(choices)}; got {describe(value)}")
        return value

    def point(self, value: object, path: str) -> Point:
        """An ``[x, y]`` pair of finite numbers (metres east, north)."""
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail(path, f"expected a point [x, y] in metres, got {describe(value)}")
        lim = MAX_COORD_M
        x = self.guard(lambda: self.number(value[0], join(path, 0), low=-lim, high=lim), None)
        y = self.number(value[1], join(path, 1), low=-lim, high=lim)
        if x is None:
            raise _Skip
        return (x, y)

    def polygon(self, value: object, path: str) -> Polygon:
        """A simple polygon of at least 3 distinct points (a repeated closing point is dropped)."""
        raw = self.sequence(value, path, max_len=MAX_POLYGON_POINTS, what="point")
        pts = self.each(raw, path, self.point)
        if len(pts) > 1 and pts[0] == pts[-1]:
            pts.pop()
        if len(pts) < 3:
            self.fail(path, f"expected a polygon of at least 3 points, got {len(pts)}")
        for i in range(len(pts)):
            if pts[i] == pts[i - 1]:
                self.fail(join(path, i), f"point {list(pts[i])} repeats the previous point")
        (x0, y0), (x1, y1) = pts[0], pts[1]
        if all((x1 - x0) * (y - y0) == (y1 - y0) * (x - x0) for x, y in pts[2:]):
            self.fail(path, "expected a polygon with a positive area, the points are collinear")
        shape = ShapelyPolygon(pts)
        if not shape.is_valid:
            self.fail(path, f"expected a simple (non-self-intersecting) polygon: {explain_validity(shape)}")
        return tuple(pts)
