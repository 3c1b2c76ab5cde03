"""The import graph keeps the layering: the onboard package needs neither the simulator nor the GCS, no cycles.

The graph is read with ``ast`` from the source (every ``import`` anywhere in a
module, including those inside functions and under ``TYPE_CHECKING``), so a
lazy import cannot hide a wrong-way dependency.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("agentd", "gcs", "sitl")

#: The pure core: no event loop, sockets, threads, clock or subprocesses, and none of agentd's I/O layers.
PURE = ("agentd.model", "agentd.planning", "agentd.negotiation", "agentd.geo")
IMPURE = (
    "asyncio", "socket", "threading", "time", "subprocess", "selectors", "zenoh", "pymavlink",
    "agentd.daemon", "agentd.transport", "agentd.autopilot", "agentd.store", "agentd.clock", "agentd.cli",
)



def module_name(path: Path, root: Path) -> str:
    """Dotted module name of a source file under ``root``."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path, module: str) -> set[str]:
    """Every module a source file imports, relative imports resolved to absolute names."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.add(name)
            # ``from pkg import sub`` may name a submodule: count it as an import of pkg.sub too.
            found.update(f"{name}.{alias.name}" for alias in node.names if alias.name != "*")
    return found


def import_graph(root: Path, packages: Iterable[str]) -> dict[str, set[str]]:
    """Module -> the modules it imports, for every source file of ``packages`` under ``root``."""
    graph: dict[str, set[str]] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            module = module_name(path, root)
            graph[module] = imports_of(path, module)
    return graph


def is_within(module: str, prefix: str) -> bool:
    """Whether ``module`` is ``prefix`` or one of its submodules."""
    return module == prefix or module.startswith(prefix + ".")


def collapse(graph: Mapping[str, set[str]], node_of) -> dict[str, set[str]]:
    """The graph between groups of modules (``node_of`` names a module's group, or None to leave it out)."""
    out: dict[str, set[str]] = defaultdict(set)
    for source, targets in graph.items():
        a = node_of(source)
        if a is None:
            continue
        out[a]
        for target in targets:
            b = node_of(target)
            if b is not None and b != a:
                out[a].add(b)
    return dict(out)


def find_cycle(graph: Mapping[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a closed path (first node repeated at the end), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)) is not None:
                return cycle
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (cycle := visit(start)) is not None:
            return cycle
    return None


def top_level(module: str) -> str | None:
    """The project package a module belongs to (None for the standard library and third parties)."""
    head = module.split(".")[0]
    return head if head in PACKAGES else None


def agentd_part(module: str) -> str | None:
    """The sub-package (or top-level module) of ``agentd`` a module belongs to."""
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "agentd" and len(parts) > 1 else None


GRAPH = import_graph(ROOT, PACKAGES)


def test_the_graph_covers_the_tree():
    assert "agentd.autopilot.items" in GRAPH and "sitl.vehicle" in GRAPH and "gcs.cli" in GRAPH
    assert "agentd.geo" in GRAPH["agentd.autopilot.items"]


def test_agentd_imports_neither_sitl_nor_gcs():
    wrong = sorted(
        f"{module} imports {target}"
        for module, targets in GRAPH.items() if is_within(module, "agentd")
        for target in targets if top_level(target) in ("sitl", "gcs")
    )
    assert not wrong, "the onboard package must not depend on the simulator or the ground station:\n" + "\n".join(wrong)


def test_no_cycle_between_top_level_packages():
    cycle = find_cycle(collapse(GRAPH, top_level))
    assert cycle is None, " -> ".join(cycle or [])


def test_no_cycle_between_agentd_parts():
    cycle = find_cycle(collapse(GRAPH, agentd_part))
    assert cycle is None, " -> ".join(cycle or [])


def test_the_pure_core_imports_no_io():
    wrong = sorted(
        f"{module} imports {target}"
        for module, targets in GRAPH.items() if any(is_within(module, p) for p in PURE)
        for target in targets if any(is_within(target, bad) for bad in IMPURE)
    )
    assert not wrong, "\n".join(wrong)


def test_the_checker_finds_a_cycle_and_a_relative_import(tmp_path):
    pkg = tmp_path / "p"
    (pkg / "a").mkdir(parents=True)
    (pkg / "b").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "b" / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("def f():\n    from ..b import y\n")
    (pkg / "b" / "y.py").write_text("from p.a.x import f\n")
    graph = import_graph(tmp_path, ["p"])
    assert "p.b.y" in graph["p.a.x"]
    parts = collapse(graph, lambda m: ".".join(m.split(".")[:2]) if m.count(".") >= 1 else None)
    assert find_cycle(parts) in (["p.a", "p.b", "p.a"], ["p.b", "p.a", "p.b"])
    assert find_cycle({"p.a": {"p.b"}, "p.b": set()}) is None


#: Loaded on a path a flying daemon rarely or never takes: each is resident memory it carries for nothing.
NOT_AT_START = (
    "agentd.timing.spin", "agentd.timing.promela", "agentd.timing.search", "agentd.timing.uppaal",  # agentd verify
    "xml.etree.ElementTree", "tempfile", "shutil",  # what they pull in
    "pyvrp",  # the patrol planner imports it when it first plans a patrol
    "matplotlib", "scipy", "aiohttp", "sitl", "gcs",
)


def test_a_starting_daemon_loads_only_what_it_flies_with():
    # a fresh interpreter, as `agentd` starts: its entry point, the CLI and the agent
    code = "import sys, agentd.cli, agentd.daemon.cli, agentd.daemon.agent; print(' '.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout.split()
    loaded = sorted(m for m in out if any(is_within(m, bad) for bad in NOT_AT_START))
    assert not loaded, f"imported at daemon start (make them lazy, with a comment saying why): {loaded}"


def test_the_verifier_names_still_load_from_agentd_timing():
    code = ("import sys, agentd.timing as t; assert 'agentd.timing.spin' not in sys.modules; "
            "from agentd.timing import check, search_planning, write_uppaal, Verdict; "
            "from agentd.timing import spin; assert t.check is spin.check and 'check' in dir(t); "
            "import agentd.timing.search as s; assert search_planning is s.search_planning; "
            "print(sorted(set(t.__all__) - set(dir(t))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT)}).stdout.strip()
    assert out == "[]"
    missing = subprocess.run([sys.executable, "-c", "import agentd.timing as t; t.no_such_name"], capture_output=True,
                             text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert missing.returncode != 0 and "has no attribute 'no_such_name'" in missing.stderr
