"""Shared fixtures: small missions built directly from the dataclasses; property tests derandomized.

Hypothesis draws its examples from a fixed seed per test (``derandomize``) and
keeps no example database, so a run is the same on every machine and every
commit: a property test that fails in CI fails here too, with the same example.

A run never hangs at exit: a Zenoh session a failed test left open keeps a
non-daemon callback thread alive, and the interpreter would wait for it forever
after printing the summary (a CI run would then time out instead of failing).
Once pytest has reported, such threads are named and the process exits with
pytest's status.
"""

from __future__ import annotations

import os
import sys
import threading
from concurrent.futures import thread as futures_thread

import pytest
from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.load_profile("deterministic")

from agentd.model.problem import FreeSpace, Problem
from sitl.batch.scenarios import paper_mission


@pytest.fixture
def paper_problem() -> Problem:
    return Problem(paper_mission(0), FreeSpace())


_EXIT = pytest.StashKey[int]()  # pytest's exit status, kept for the exit below


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    session.config.stash[_EXIT] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    pooled = set(getattr(futures_thread, "_threads_queues", {}))  # executor workers: shutdown joins them cleanly
    left = [t for t in threading.enumerate()
            if t is not threading.main_thread() and t.is_alive() and not t.daemon and t not in pooled]
    if not left:
        return
    names = ", ".join(sorted({t.name for t in left}))
    sys.stdout.flush()
    sys.stderr.write(f"conftest: {len(left)} non-daemon thread(s) still running ({names}): a session or task a test "
                     "left open; exiting with pytest's status instead of waiting for them\n")
    sys.stderr.flush()
    os._exit(config.stash.get(_EXIT, 1))
