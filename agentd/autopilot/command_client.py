"""Sans-IO MAVLink command protocol: one COMMAND_LONG and its COMMAND_ACK, with retries.

Theory of operation
-------------------
``start`` returns the COMMAND_LONG to send (confirmation 0) and sets a deadline.
If no COMMAND_ACK for that command arrives by then, ``poll`` resends it with the
confirmation field incremented, as the MAVLink command protocol asks, at most
``retries`` times. MAV_RESULT_IN_PROGRESS stops the resending and waits, up to
``progress_timeout``, for the final result. ACCEPTED ends in DONE; any other
result, or silence after every retry, ends in FAILED with ``result`` and
``failure`` saying why. The transitions are all in ``COMMAND_TRANSITIONS``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

from agentd.autopilot.errors import TransitionError


class Cmd(enum.IntEnum):
    """The MAV_CMD values this adapter sends (all from the common dialect)."""

    MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
    MAV_CMD_NAV_LAND = 21
    MAV_CMD_NAV_TAKEOFF = 22
    MAV_CMD_DO_SET_MODE = 176
    MAV_CMD_DO_PAUSE_CONTINUE = 193
    MAV_CMD_DO_SET_MISSION_CURRENT = 224
    MAV_CMD_MISSION_START = 300
    MAV_CMD_COMPONENT_ARM_DISARM = 400
    MAV_CMD_SET_MESSAGE_INTERVAL = 511


class CommandResult(enum.IntEnum):
    """MAV_RESULT, the code carried by COMMAND_ACK."""

    MAV_RESULT_ACCEPTED = 0
    MAV_RESULT_TEMPORARILY_REJECTED = 1
    MAV_RESULT_DENIED = 2
    MAV_RESULT_UNSUPPORTED = 3
    MAV_RESULT_FAILED = 4
    MAV_RESULT_IN_PROGRESS = 5
    MAV_RESULT_CANCELLED = 6
    MAV_RESULT_COMMAND_LONG_ONLY = 7
    MAV_RESULT_COMMAND_INT_ONLY = 8


def command_name(command: int) -> str:
    """The MAV_CMD name of ``command`` (or its number)."""
    try:
        return Cmd(command).name
    except ValueError:
        return f"MAV_CMD({command})"


def command_result_name(result: int) -> str:
    """The MAV_RESULT name of ``result`` (or its number)."""
    try:
        return CommandResult(result).name
    except ValueError:
        return f"MAV_RESULT({result})"


@dataclass(frozen=True, kw_only=True)
class SendCommand:
    """A COMMAND_LONG to send; ``None`` params travel as NaN ("unset", e.g. current position)."""

    command: int
    confirmation: int
    params: tuple[float | None, ...]


class CommandState(enum.Enum):
    IDLE = "idle"
    AWAIT_ACK = "await_ack"
    IN_PROGRESS = "in_progress"
    DONE = "done"
    FAILED = "failed"


class CommandEvent(enum.Enum):
    START = "start"
    ACCEPTED = "accepted"
    IN_PROGRESS = "in_progress"
    REJECTED = "rejected"  # any final result but ACCEPTED
    TIMEOUT = "timeout"  # no ACK yet, retries left: resend
    GIVE_UP = "give_up"
    CANCEL = "cancel"


_S, _E = CommandState, CommandEvent
COMMAND_TRANSITIONS: dict[CommandState, dict[CommandEvent, CommandState]] = {
    _S.IDLE: {_E.START: _S.AWAIT_ACK},
    _S.AWAIT_ACK: {
        _E.ACCEPTED: _S.DONE,
        _E.IN_PROGRESS: _S.IN_PROGRESS,
        _E.REJECTED: _S.FAILED,
        _E.TIMEOUT: _S.AWAIT_ACK,
        _E.GIVE_UP: _S.FAILED,
        _E.CANCEL: _S.FAILED,
    },
    _S.IN_PROGRESS: {
        _E.ACCEPTED: _S.DONE,
        _E.IN_PROGRESS: _S.IN_PROGRESS,
        _E.REJECTED: _S.FAILED,
        _E.GIVE_UP: _S.FAILED,
        _E.CANCEL: _S.FAILED,
    },
    _S.DONE: {},
    _S.FAILED: {},
}


class CommandTransaction:
    """One command sent until acknowledged; see the module docstring."""

    def __init__(
        self,
        command: int,
        params: Sequence[float | None] = (),
        *,
        timeout: float,
        retries: int,
        progress_timeout: float | None = None,
    ) -> None:
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG has 7 params, got {len(params)}")
        for t in (timeout, progress_timeout if progress_timeout is not None else timeout):
            if not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
                raise ValueError(f"timeouts must be finite numbers > 0, got {t!r}")
        if not isinstance(retries, int) or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
        self.command = command
        self.params: tuple[float | None, ...] = tuple(params) + (0.0,) * (7 - len(params))
        self.timeout = float(timeout)
        self.progress_timeout = float(progress_timeout if progress_timeout is not None else 10 * timeout)
        self.retries = retries
        self.state = CommandState.IDLE
        self.deadline: float | None = None
        self.result: int | None = None
        self.failure: str | None = None
        self.resends = 0
        self.timeouts = 0

    @property
    def finished(self) -> bool:
        return self.state in (CommandState.DONE, CommandState.FAILED)

    def _move(self, event: CommandEvent) -> None:
        try:
            self.state = COMMAND_TRANSITIONS[self.state][event]
        except KeyError:
            raise TransitionError("command " + command_name(self.command), self.state.name, event.name) from None
        if self.finished:
            self.deadline = None

    def _send(self, now: float) -> list[SendCommand]:
        self.deadline = now + self.timeout
        return [SendCommand(command=self.command, confirmation=min(self.resends, 255), params=self.params)]

    def start(self, now: float) -> list[SendCommand]:
        """Begin: send the COMMAND_LONG."""
        self._move(CommandEvent.START)
        return self._send(now)

    def receive_ack(self, result: int, now: float) -> list[SendCommand]:
        """A COMMAND_ACK for this command arrived with ``result``."""
        self.result = result
        if result == CommandResult.MAV_RESULT_ACCEPTED:
            self._move(CommandEvent.ACCEPTED)
        elif result == CommandResult.MAV_RESULT_IN_PROGRESS:
            self._move(CommandEvent.IN_PROGRESS)
            self.deadline = now + self.progress_timeout
        else:
            self._move(CommandEvent.REJECTED)
            self.failure = f"{command_name(self.command)} refused: {command_result_name(result)}"
        return []

    def poll(self, now: float) -> list[SendCommand]:
        """Let time pass: resend, or give up once the retries are spent."""
        if self.finished or self.deadline is None or now < self.deadline:
            return []
        self.timeouts += 1
        if self.state is CommandState.IN_PROGRESS:
            self._move(CommandEvent.GIVE_UP)
            self.failure = f"{command_name(self.command)} still in progress after {self.progress_timeout:g} s"
            return []
        if self.resends >= self.retries:
            self._move(CommandEvent.GIVE_UP)
            self.failure = (f"no COMMAND_ACK for {command_name(self.command)} "
                            f"after {self.retries} retries of {self.timeout:g} s")
            return []
        self.resends += 1
        self._move(CommandEvent.TIMEOUT)
        return self._send(now)

    def cancel(self, now: float) -> list[SendCommand]:
        """Stop waiting (closing, or the caller was cancelled)."""
        if not self.finished and self.state is not CommandState.IDLE:
            self._move(CommandEvent.CANCEL)
            self.failure = f"{command_name(self.command)} cancelled by the companion"
        return []
