"""The error types of the SITL and batch-simulator package."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario or its event schedule is invalid (bad syntax, bad value, or it cannot apply to the mission).

    A ``ValueError`` so callers that validate configuration generically still catch it.
    """
