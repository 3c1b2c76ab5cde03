"""Shared fixtures: small missions built directly from the dataclasses."""

from __future__ import annotations

import pytest

from agentd.model.problem import FreeSpace, Problem
from sitl.batch.scenarios import paper_mission


@pytest.fixture
def paper_problem() -> Problem:
    return Problem(paper_mission(0), FreeSpace())
