"""The few error types of the onboard agent.

Three families, kept apart on purpose:
- ``MissionError``: the operator gave bad input (a mission template, a command).
- ``PeerProtocolError``: a peer or the autopilot sent something malformed.
- anything else is our bug and is allowed to propagate.
"""

from __future__ import annotations


class AgentError(Exception):
    """Base of every error this package raises on purpose."""


class MissionError(AgentError):
    """The operator's mission template or command is invalid.

    ``source`` names the file (or message), ``path`` the field path inside it
    (for example ``targets[3].position``) and the message says what was expected.
    """

    def __init__(self, message: str, *, source: str = "<mission>", path: str = "") -> None:
        self.source = source
        self.path = path
        self.detail = message
        where = f"{source}: {path}: " if path else f"{source}: "
        super().__init__(where + message)


class UnreachableError(MissionError):
    """A point cannot be reached from another without crossing a no-fly zone."""


class PeerProtocolError(AgentError):
    """A message from a peer, the GCS or the autopilot is malformed or forged."""


class PlanningError(AgentError):
    """The planning core was called with inputs that break its contract."""
