"""The GCS's error types; each carries its exit code and how it is reported, as click's exceptions do.

- ``UsageError`` (exit 2): the operator gave a bad option value; ``option`` names it.
- ``BadInput`` (exit 2): a bad mission template or zone (an ``agentd.errors.MissionError``
  as the model reported it).
- ``GcsFailure`` (exit 1): the command was well formed but did not achieve its end
  (no vehicle answered, nothing to report, an output could not be written).

``as_gcs_error`` turns the errors the onboard packages raise into these, so the
command line reports every error the same way: ``error.show(command)``.
See docs/GCS.md for the exit codes.
"""

from __future__ import annotations

import sys
from typing import TextIO

from agentd.errors import AgentError, MissionError
from agentd.transport.base import TransportError


class GcsError(AgentError):
    """An error a ``gcs`` command ends with: ``exit_code`` and the word that introduces it on stderr."""

    exit_code = 1
    label = "failed"

    def show(self, command: str, file: TextIO | None = None) -> int:
        """Report it as ``gcs <command>: <label>: <message>`` on stderr; the exit code."""
        print(f"gcs {command}: {self.label}: {self}", file=file if file is not None else sys.stderr)
        return self.exit_code


class UsageError(GcsError):
    """An option value the operator gave is invalid; ``option`` names the option."""

    exit_code = 2
    label = "error"

    def __init__(self, option: str, message: str) -> None:
        self.option = option
        self.detail = message
        super().__init__(f"{option}: {message}")


class BadInput(GcsError):
    """The operator's mission template or zone is invalid (the model's MissionError, message kept)."""

    exit_code = 2
    label = "error"


class GcsFailure(GcsError):
    """The command ran but failed (the network, the fleet or the file system said no)."""


def as_gcs_error(e: GcsError | MissionError | TransportError) -> GcsError:
    """The GCS error for ``e``: bad input (exit 2) for a MissionError, a failure (exit 1) for the network."""
    if isinstance(e, GcsError):
        return e
    if isinstance(e, MissionError):
        return BadInput(str(e))
    return GcsFailure(str(e))


class ActionRefused(AgentError):
    """An operator action from the ``gcs serve`` page was refused before anything was signed or sent."""
