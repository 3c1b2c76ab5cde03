"""Strict readers for plain data (YAML or msgpack): each failure is one MissionError.

Every reader takes the value and its field path (``targets[3].position``) and
either returns a clean Python value or raises ``MissionError`` naming the source,
the path and what was expected.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Collection, Mapping
from typing import Any, NoReturn

from shapely.geometry import Polygon as ShapelyPolygon
from shapely.validation import explain_validity

from agentd.errors import MissionError
from agentd.model.mission import Point, Polygon


def join(path: str, key: str | int) -> str:
    """The field path of ``key`` inside ``path``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def describe(value: object) -> str:
    """A short, readable rendering of an offending value and its type."""
    kind = {bool: "boolean", int: "integer", float: "number", str: "string", list: "list", dict: "mapping"}
    name = "null" if value is None else kind.get(type(value), type(value).__name__)
    text = repr(value)
    return f"{name} {text if len(text) <= 40 else text[:37] + '...'}"


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


class Reader:
    """Reads one document, remembering its source for every error it raises."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, message: str, error: type[MissionError] = MissionError) -> NoReturn:
        raise error(message, source=self.source, path=path)

    def mapping(
        self, value: object, path: str, *, required: Collection[str] = (), optional: Collection[str] = ()
    ) -> dict[str, Any]:
        """A mapping with string keys, every required key and no unknown one."""
        if not isinstance(value, Mapping):
            self.fail(path, f"expected a mapping, got {describe(value)}")
        allowed = [*required, *optional]
        for key in value:
            if not isinstance(key, str):
                self.fail(path, f"keys must be strings, got {describe(key)}")
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                self.fail(join(path, key), f"unknown key{hint}; expected one of: {', '.join(allowed)}")
        for key in required:
            if key not in value:
                self.fail(join(path, key), "required field is missing")
        return dict(value)

    def sequence(self, value: object, path: str, *, min_len: int = 0, what: str = "item") -> list[Any]:
        """A list (YAML sequence) of at least ``min_len`` items."""
        if not isinstance(value, (list, tuple)):
            self.fail(path, f"expected a list, got {describe(value)}")
        if len(value) < min_len:
            self.fail(path, f"expected at least {min_len} {what}{'s' if min_len != 1 else ''}, got {len(value)}")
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
            self.fail(path, f"expected a finite number, got {value!r}")
        too_low = low is not None and (x <= low if low_open else x < low)
        too_high = high is not None and (x >= high if high_open else x > high)
        if too_low or too_high:
            lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
            hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
            self.fail(path, f"expected a number {' and '.join(s for s in (lo, hi) if s)}, got {value!r}")
        return x

    def integer(self, value: object, path: str, *, low: int | None = None, high: int | None = None) -> int:
        """A whole number (not a boolean, not 1.0) within ``[low, high]``."""
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(path, f"expected an integer, got {describe(value)}")
        if (low is not None and value < low) or (high is not None and value > high):
            bounds = " and ".join(s for s in (low is not None and f">= {low}", high is not None and f"<= {high}") if s)
            self.fail(path, f"expected an integer {bounds}, got {value}")
        return value

    def string(self, value: object, path: str) -> str:
        """A non-empty string without surrounding whitespace."""
        if not isinstance(value, str):
            numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
            hint = ' (quote it, e.g. id: "1")' if numeric else ""
            self.fail(path, f"expected a string, got {describe(value)}{hint}")
        if not value or value != value.strip():
            self.fail(path, f"expected a non-empty string without surrounding spaces, got {value!r}")
        return value

    def choice(self, value: object, path: str, choices: Collection[str]) -> str:
        """One of a fixed set of strings."""
        if not isinstance(value, str) or value not in choices:
            self.fail(path, f"expected one of {', '.join(choices)}; got {describe(value)}")
        return value

    def point(self, value: object, path: str) -> Point:
        """An ``[x, y]`` pair of finite numbers (metres east, north)."""
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail(path, f"expected a point [x, y] in metres, got {describe(value)}")
        return (self.number(value[0], join(path, 0)), self.number(value[1], join(path, 1)))

    def polygon(self, value: object, path: str) -> Polygon:
        """A simple polygon of at least 3 distinct points (a repeated closing point is dropped)."""
        raw = self.sequence(value, path, what="point")
        pts = [self.point(p, join(path, i)) for i, p in enumerate(raw)]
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
