"""Reading a mission file safely: bounded size, strict UTF-8, no alias bombs, a line for every field.

``read_document`` turns the bytes of a file into plain data plus a map from each
field path (``targets[3].position``) to the line it starts on, or raises
``MissionError`` naming the file and line. It refuses, before building anything
large: a file over ``MAX_FILE_BYTES``, bytes that are not UTF-8, and a document
whose aliases would expand to more than ``MAX_NODES`` values (the "billion
laughs" bomb) or refer to themselves. libyaml already caps nesting depth.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from agentd.errors import MissionError

MAX_FILE_BYTES = 1 << 20  # a 500-target mission with large zones is ~100 kB
MAX_NODES = 200_000  # scalars, lists and mappings after alias expansion

_SafeLoader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml is ~10x faster


class _Loader(_SafeLoader):  # type: ignore[valid-type,misc]
    """SafeLoader that reads 1e-4 as a number (YAML 1.2) and rejects duplicate keys."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            self.flatten_mapping(node)  # type: ignore[no-untyped-call]  # resolve '<<' merge keys first
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)  # type: ignore[no-untyped-call]
            if key != "<<" and isinstance(key, (str, int, float, bool)) and key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"duplicate key {_short(key)}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)  # type: ignore[no-untyped-call]

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        # int() of a huge literal is slow, and past 4300 digits a ValueError no YAML error handler expects
        if len(node.value) > 100:
            raise yaml.constructor.ConstructorError(None, None, f"an integer of {len(node.value)} digits is far "
                                                    "outside any plausible value", node.start_mark)
        return super().construct_yaml_int(node)  # type: ignore[no-untyped-call]


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)


_Loader.add_implicit_resolver(  # type: ignore[no-untyped-call]
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


def _short(value: object, limit: int = 40) -> str:
    text = repr(value) if not isinstance(value, str) or len(value) < 4 * limit else repr(value[: 4 * limit])
    return text if len(text) <= limit else text[: limit - 3] + "..."


def read_file(source: str) -> bytes:
    """The bytes of ``source``, refusing a file larger than ``MAX_FILE_BYTES`` without reading it whole."""
    try:
        with open(source, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as e:
        raise MissionError(f"cannot read the mission template: {e.strerror or e}", source=source) from None
    if len(data) > MAX_FILE_BYTES:
        raise MissionError(f"the file is larger than {MAX_FILE_BYTES // 1024} KiB; a mission template is far smaller",
                           source=source)
    return data


def read_document(raw: bytes, source: str) -> tuple[object, dict[str, int]]:
    """Plain data and the line (1-based) of every field path, from the bytes of one YAML document."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        col = e.start - (raw.rfind(b"\n", 0, e.start) + 1) + 1
        raise MissionError(f"invalid UTF-8 at line {line}, column {col} (byte 0x{raw[e.start]:02x}): "
                           "save the file as UTF-8", source=source) from None
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None, {}
        _check_size(node, source)
        lines = _lines(node)
        data = loader.construct_document(node)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(e, "problem", None) or str(e)
        raise MissionError(f"invalid YAML{where}: {problem}", source=source) from None  # the line is in the text
    finally:
        loader.dispose()
    return data, lines


def _check_size(root: yaml.Node, source: str) -> None:
    """Refuse a document whose expanded size exceeds MAX_NODES or whose aliases refer to themselves."""
    sizes: dict[int, int] = {}
    # iterative post-order walk over the node graph (aliases make it a DAG, or worse a cycle)
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    open_: set[int] = set()
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            open_.discard(key)
            sizes[key] = 1 + sum(sizes[id(c)] for c in _children(node))
            if sizes[key] > MAX_NODES:
                line = node.start_mark.line + 1
                raise MissionError(f"the document expands to more than {MAX_NODES} values (aliases repeating "
                                   f"aliases?) from line {line}", source=source)
            continue
        if key in sizes:
            continue
        if key in open_:
            line = node.start_mark.line + 1
            raise MissionError(f"an alias refers to the value that contains it (line {line})", source=source)
        open_.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in sizes)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _lines(root: yaml.Node) -> dict[str, int]:
    """Field path -> line where that field's key (or list item) starts; bounded since _check_size passed."""
    from agentd.model._schema import join

    lines: dict[str, int] = {"": root.start_mark.line + 1}
    stack: list[tuple[yaml.Node, str]] = [(root, "")]
    while stack:
        node, path = stack.pop()
        if isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                here = join(path, i)
                lines.setdefault(here, item.start_mark.line + 1)
                stack.append((item, here))
        elif isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.value != "<<":
                    here = join(path, k.value)
                    lines.setdefault(here, k.start_mark.line + 1)
                    stack.append((v, here))
    return lines
