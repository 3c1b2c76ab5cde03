"""Shared fixtures: small missions built directly from the dataclasses; property tests derandomized.

Hypothesis draws its examples from a fixed seed per test (``derandomize``) and
keeps no example database, so a run is the same on every machine and every
commit: a property test that fails in CI fails here too, with the same example.
"""

from __future__ import annotations

import pytest
from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None)
settings.load_profile("deterministic")

from agentd.model.problem import FreeSpace, Problem
from sitl.batch.scenarios import paper_mission


@pytest.fixture
def paper_problem() -> Problem:
    return Problem(paper_mission(0), FreeSpace())
