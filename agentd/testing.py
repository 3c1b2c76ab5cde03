"""Helpers that ship with agentd, so tests of the daemon are fast, deterministic and bounded.

- :class:`FakeClock`: mission time that only moves when told to.
- :class:`MemoryHub`: a linked in-memory network; ``MemoryHub().transport(vehicle_id)``
  gives one endpoint with the same semantics as the Zenoh transport, plus
  drop/delay hooks and link cuts (``disconnect``, ``partition``, ``heal``).
- :func:`until`: poll a condition on the event loop with a deadline.
- :func:`vehicle_environment`: an interpreter that has only what a vehicle installs.
"""

from __future__ import annotations

import asyncio
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Literal, overload

from agentd.clock import FakeClock
from agentd.transport.memory import MemoryHub, MemoryTransport

__all__ = ["FakeClock", "MemoryHub", "MemoryTransport", "VehicleEnvironment", "until", "vehicle_distributions",
           "vehicle_environment"]


@overload
async def until(cond: Callable[[], object], timeout: float, *, every: float = ..., what: str = ...,
                fail: Literal[True] = ...) -> float: ...


@overload
async def until(cond: Callable[[], object], timeout: float, *, every: float = ..., what: str = ...,
                fail: Literal[False]) -> float | None: ...


async def until(cond: Callable[[], object], timeout: float, *, every: float = 0.01, what: str = "condition",
                fail: bool = True) -> float | None:
    """Wait until ``cond()`` is true; the seconds it took.

    After ``timeout`` seconds: AssertionError naming ``what``, or None with ``fail=False``
    (for a test that expects the condition never to hold).
    """
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            if fail:
                raise AssertionError(f"{what} not met within {timeout:g} s")
            return None
        await asyncio.sleep(every)
    return time.monotonic() - t0


# Run inside the vehicle's interpreter: put its two directories on the path, then act.
_BOOT = r"""
import importlib, json, pkgutil, sys
project, site, what, *args = sys.argv[1:]
sys.path[:0] = [project, site]
if what == "imports":  # import every agentd module, then say what is there and what is not
    import agentd
    names = [m.name for m in pkgutil.walk_packages(agentd.__path__, "agentd.")]
    for name in names:
        importlib.import_module(name)
    absent = []
    for other in args:
        try:
            importlib.import_module(other)
        except ModuleNotFoundError:
            absent.append(other)
    print(json.dumps({"imported": names, "absent": absent, "loaded": sorted(sys.modules)}))
else:  # "module:function": a console script, run the way its entry point says
    module, _, func = what.partition(":")
    sys.argv = list(args)
    sys.exit(getattr(importlib.import_module(module), func)())
"""


# Distributions that declare more than they need to run what agentd calls: PyVRP declares matplotlib and tqdm
# for its plotting and progress helpers, never imported by a solve. A vehicle installs it with
# `pip install --no-deps pyvrp vrplib` (docs/DEPLOY.md); the vehicle test proves the daemon runs so.
RUNTIME_REQUIRES = {"pyvrp": ("numpy", "vrplib")}


def vehicle_distributions(pyproject: Path, extras: tuple[str, ...] = ()) -> dict[str, metadata.Distribution]:
    """The installed distributions the project's core dependencies (plus ``extras``) need, transitively."""
    from packaging.requirements import Requirement  # the [test] extra: not on a vehicle
    from packaging.utils import canonicalize_name

    project = tomllib.loads(pyproject.read_text())["project"]
    wanted = list(project["dependencies"]) + [r for e in extras for r in project["optional-dependencies"][e]]
    found: dict[str, metadata.Distribution] = {}
    todo = [Requirement(r) for r in wanted]
    while todo:
        req = todo.pop()
        name = canonicalize_name(req.name)
        if name in found or (req.marker is not None and not req.marker.evaluate({"extra": ""})):
            continue
        dist = metadata.distribution(req.name)
        found[name] = dist
        needs = RUNTIME_REQUIRES.get(name)
        todo.extend(Requirement(r) for r in (needs if needs is not None else dist.requires or ()))
    return found


@dataclass(frozen=True, kw_only=True)
class VehicleEnvironment:
    """A project dir holding only ``agentd`` and a site dir holding only the vehicle's distributions."""

    project: Path
    site: Path
    isolated: bool = True  # False: this environment as it is (a baseline to compare with)

    def argv(self, what: str, *args: str) -> list[str]:
        """Command line of the vehicle's interpreter doing ``what``: "imports" or a "module:function" entry point.

        Isolated, it is ``python -I -S``: no site-packages, no PYTHONPATH, no user site; only the two directories.
        """
        flags = ["-I", "-S"] if self.isolated else []
        return [sys.executable, *flags, "-c", _BOOT, str(self.project), str(self.site), what, *args]


def vehicle_environment(root: Path, dest: Path) -> VehicleEnvironment:
    """Link ``root``'s agentd and the vehicle's distributions (from this environment) under ``dest``."""
    env = VehicleEnvironment(project=dest / "project", site=dest / "site")
    env.project.mkdir(parents=True)
    env.site.mkdir(parents=True)
    (env.project / "agentd").symlink_to(root / "agentd", target_is_directory=True)
    for dist in vehicle_distributions(root / "pyproject.toml").values():
        if dist.files is None:
            raise RuntimeError(f"{dist.metadata['Name']} has no RECORD: cannot tell its files")
        for top in {f.parts[0] for f in dist.files if f.parts[0] != ".."}:
            if not (env.site / top).exists():
                (env.site / top).symlink_to(Path(str(dist.locate_file(top))))
    return env
