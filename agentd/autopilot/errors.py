"""Errors of the MAVLink autopilot adapter.

Two kinds, kept apart on purpose (h11's local/remote split):
- ``AutopilotError`` and its subclasses: the vehicle or the link did not do what
  we asked (no heartbeat, a NACK, a timeout after every retry). The daemon
  catches these, logs them and decides what to do next.
- ``TransitionError``: one of our state machines was driven through a move its
  table does not allow. That is a bug in our code, so it is not an
  ``AgentError`` and nobody should catch it.
"""

from __future__ import annotations

from agentd.errors import AgentError


class AutopilotError(AgentError):
    """The autopilot did not do what was asked; the message says what and why."""


class LinkError(AutopilotError):
    """The MAVLink URL is malformed or its UDP socket cannot be opened."""


class MissionTransferError(AutopilotError):
    """A mission upload or download failed; ``result`` is the MAV_MISSION_RESULT name if the vehicle sent one."""

    def __init__(self, message: str, *, result: str | None = None) -> None:
        self.result = result
        super().__init__(message)


class CommandError(AutopilotError):
    """A COMMAND_LONG was refused or never acknowledged; ``result`` is the MAV_RESULT value, None on timeout."""

    def __init__(self, message: str, *, command: int, result: int | None = None) -> None:
        self.command = command
        self.result = result
        super().__init__(message)


class TransitionError(RuntimeError):
    """A state machine received an event its transition table does not allow in its state (our bug)."""

    def __init__(self, machine: str, state: str, event: str) -> None:
        self.machine = machine
        self.state = state
        self.event = event
        super().__init__(f"{machine}: event {event} is not allowed in state {state}")
