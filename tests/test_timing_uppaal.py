"""The UPPAAL 4.x export is well-formed and matches the flat-system DTD's structure."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from agentd.timing import default_network, to_uppaal, write_uppaal
from agentd.timing.network import DEFAULT_HANDOFFS

# Children allowed by UPPAAL's flat-1_2.dtd, in order; "?" optional, "+" one or more, "*" any.
NTA = [("imports", "?"), ("declaration", "?"), ("template", "+"), ("instantiation", "?"),
       ("system", "1"), ("queries", "?")]
TEMPLATE = [("name", "1"), ("parameter", "?"), ("declaration", "?"), ("location", "+"),
            ("branchpoint", "*"), ("init", "1"), ("transition", "*")]
LOCATION = [("name", "?"), ("label", "*"), ("urgent", "?"), ("committed", "?")]
TRANSITION = [("source", "1"), ("target", "1"), ("label", "*"), ("nail", "*")]
QUERIES = [("query", "*")]
QUERY = [("formula", "1"), ("comment", "?")]
LOCATION_LABELS = {"invariant", "exponentialrate", "comments", "testcodeEnter", "testcodeExit"}
TRANSITION_LABELS = {"select", "guard", "synchronisation", "assignment", "comments", "probability"}


def conforms(element: ET.Element, content: list[tuple[str, str]]) -> None:
    """Assert the children of ``element`` follow the DTD content model ``content``."""
    tags = [child.tag for child in element]
    pattern = "".join(f"(?:{tag},){'' if n == '1' else n}" for tag, n in content)
    assert re.fullmatch(pattern, "".join(t + "," for t in tags)), f"<{element.tag}> children {tags}"


def check_structure(text: str) -> ET.Element:
    assert text.startswith('<?xml version="1.0" encoding="utf-8"?>\n<!DOCTYPE nta PUBLIC')
    root = ET.fromstring(text)
    assert root.tag == "nta"
    conforms(root, NTA)
    ids: list[str] = []
    for template in root.iter("template"):
        conforms(template, TEMPLATE)
        assert (template.findtext("name") or "").isidentifier()
        local = set()
        for loc in template.findall("location"):
            conforms(loc, LOCATION)
            assert loc.get("id"), "every location has an id"
            ids.append(loc.get("id") or "")
            local.add(loc.get("id"))
            assert all(label.get("kind") in LOCATION_LABELS for label in loc.findall("label"))
        init = template.find("init")
        assert init is not None and init.get("ref") in local, "init refers to a location of its template"
        for edge in template.findall("transition"):
            conforms(edge, TRANSITION)
            for end in ("source", "target"):
                assert edge.find(end).get("ref") in local, f"transition {end} refers to an existing location"  # type: ignore[union-attr]
            kinds = [label.get("kind") for label in edge.findall("label")]
            assert set(kinds) <= TRANSITION_LABELS and len(kinds) == len(set(kinds))
    assert len(ids) == len(set(ids)), "location ids are unique in the document (XML ID)"
    queries = root.find("queries")
    assert queries is not None
    conforms(queries, QUERIES)
    for query in queries:
        conforms(query, QUERY)
    return root


def test_export_is_well_formed_uppaal() -> None:
    net = default_network(planning=4)
    root = check_structure(to_uppaal(net))
    names = [t.findtext("name") for t in root.iter("template")]
    assert names == ["Perceptor", "Reactive", "SafePath", "Planning", "Broker"]
    assert root.findtext("system") == "system Perceptor, Reactive, SafePath, Planning, Broker;"
    assert [q.findtext("formula") for q in root.iter("query")] == ["A[] not Perceptor.Error"]
    decl = root.findtext("declaration") or ""
    for line in ("const int deadline = 10;", "const int BR_time = 1;", "const int PL_time = 4;",
                 "const int MAX_REPLANS = 1;", "chan stimulus, safe_path, planning, broker, reaction_completed;"):
        assert line in decl


def test_every_handoff_of_the_table_is_an_edge() -> None:
    root = ET.fromstring(to_uppaal(default_network()))
    templates = {t.findtext("name"): t for t in root.iter("template")}
    for h in DEFAULT_HANDOFFS:
        syncs = [label.text for label in templates[h.source].iter("label") if label.get("kind") == "synchronisation"]
        assert f"{h.channel}!" in syncs
    broker_guards = [label.text for label in templates["Broker"].iter("label") if label.get("kind") == "guard"]
    assert "replans < MAX_REPLANS" in broker_guards and "replans >= MAX_REPLANS" in broker_guards


@pytest.mark.parametrize("strict,urgent", [(True, True), (False, True), (True, False), (False, False)])
def test_semantics_are_visible_in_the_export(strict: bool, urgent: bool) -> None:
    root = check_structure(to_uppaal(default_network(strict=strict, urgent=urgent)))
    perceptor = next(t for t in root.iter("template") if t.findtext("name") == "Perceptor")
    guards = {label.text for label in perceptor.iter("label") if label.get("kind") == "guard"}
    assert guards == ({"x < deadline", "x >= deadline"} if strict else {"x <= deadline", "x > deadline"})
    urgent_locations = [loc for loc in root.iter("location") if loc.find("urgent") is not None]
    assert len(urgent_locations) == (4 if urgent else 0)


def test_write_uppaal_writes_the_same_text(tmp_path: Path) -> None:
    net = default_network()
    path = write_uppaal(net, tmp_path / "agent.xml")
    assert path.read_text(encoding="utf-8") == to_uppaal(net)
