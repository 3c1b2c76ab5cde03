"""The GCS's error types, split by exit code (see docs/GCS.md).

- ``UsageError`` (exit 2): the operator gave a bad option value; ``option`` names it.
  A bad mission template or zone is ``agentd.errors.MissionError``, also exit 2.
- ``GcsFailure`` (exit 1): the command was well formed but did not achieve its end
  (no vehicle answered, nothing to report, an output could not be written).
"""

from __future__ import annotations

from agentd.errors import AgentError


class UsageError(AgentError):
    """An option value the operator gave is invalid; ``option`` names the option."""

    def __init__(self, option: str, message: str) -> None:
        self.option = option
        self.detail = message
        super().__init__(f"{option}: {message}")


class GcsFailure(AgentError):
    """The command ran but failed (the network, the fleet or the file system said no)."""


class ActionRefused(AgentError):
    """An operator action from the ``gcs serve`` page was refused before anything was signed or sent."""
