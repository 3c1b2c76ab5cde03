"""Sans-IO MAVLink mission protocol client: mission upload and download as state machines.

Theory of operation
-------------------
Each transfer is one object fed with what the vehicle said (``receive_*``) and
with the time (``poll(now)``); every call returns the messages to send now, as
small ``Send*`` action values. Nothing here touches a socket or a clock: the
``Autopilot`` pumps datagrams in and actions out, and tests script a vehicle.

Upload (we send, the vehicle pulls)::

    MISSION_COUNT ->  <- MISSION_REQUEST_INT 0   MISSION_ITEM_INT 0 ->  ...  <- MISSION_ACK

Download (the vehicle sends, we pull)::

    MISSION_REQUEST_LIST ->  <- MISSION_COUNT   MISSION_REQUEST_INT 0 ->  <- MISSION_ITEM_INT 0  ...  MISSION_ACK ->

Timeouts and retries follow the MAVLink mission protocol: after every message we
send, a deadline of ``timeout`` seconds starts; if it passes without an answer
we resend the last message, at most ``retries`` times in a row. A repeated
request for an item we already sent means the vehicle lost it: we resend it and
that counts against the same budget, so a vehicle that keeps asking for the same
item cannot keep us busy forever. Progress (a request for a new item, a new item
received) refills the budget. A transfer therefore ends, in DONE or FAILED,
within about ``(n_items + 1) * (retries + 1) * timeout`` seconds.

Every transition is in the two tables below; an event the table does not list
for the current state raises ``TransitionError`` (a bug in the driver, never
something a vehicle can provoke: what a vehicle sends is classified into events
that the tables accept, bad input included).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from agentd.autopilot.errors import TransitionError
from agentd.autopilot.items import MAV_MISSION_TYPE_MISSION, MissionItem


class MissionResult(enum.IntEnum):
    """MAV_MISSION_RESULT, the code carried by MISSION_ACK."""

    MAV_MISSION_ACCEPTED = 0
    MAV_MISSION_ERROR = 1
    MAV_MISSION_UNSUPPORTED_FRAME = 2
    MAV_MISSION_UNSUPPORTED = 3
    MAV_MISSION_NO_SPACE = 4
    MAV_MISSION_INVALID = 5
    MAV_MISSION_INVALID_PARAM1 = 6
    MAV_MISSION_INVALID_PARAM2 = 7
    MAV_MISSION_INVALID_PARAM3 = 8
    MAV_MISSION_INVALID_PARAM4 = 9
    MAV_MISSION_INVALID_PARAM5_X = 10
    MAV_MISSION_INVALID_PARAM6_Y = 11
    MAV_MISSION_INVALID_PARAM7 = 12
    MAV_MISSION_INVALID_SEQUENCE = 13
    MAV_MISSION_DENIED = 14
    MAV_MISSION_OPERATION_CANCELLED = 15


def result_name(code: int) -> str:
    """The MAV_MISSION_RESULT name of ``code`` (or the number, if it is not one we know)."""
    try:
        return MissionResult(code).name
    except ValueError:
        return f"MAV_MISSION_RESULT({code})"


# -- actions: what the driver must send ------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class SendCount:
    count: int
    mission_type: int


@dataclass(frozen=True, kw_only=True)
class SendItem:
    item: MissionItem


@dataclass(frozen=True, kw_only=True)
class SendRequestList:
    mission_type: int


@dataclass(frozen=True, kw_only=True)
class SendRequest:
    seq: int
    mission_type: int


@dataclass(frozen=True, kw_only=True)
class SendAck:
    result: MissionResult
    mission_type: int


Action = SendCount | SendItem | SendRequestList | SendRequest | SendAck


@dataclass
class TransferStats:
    """Counters of one transfer; the Autopilot adds them to its own."""

    retries: int = 0
    timeouts: int = 0
    duplicates: int = 0
    nacks: int = 0


# -- the tables -------------------------------------------------------------------------


class UploadState(enum.Enum):
    IDLE = "idle"
    AWAIT_REQUEST = "await_request"  # MISSION_COUNT sent, no request yet
    SENDING = "sending"  # answering requests, waiting for the next one or the ACK
    DONE = "done"
    FAILED = "failed"


class UploadEvent(enum.Enum):
    START = "start"
    REQUEST = "request"  # a request for an item in range (new or repeated)
    BAD_REQUEST = "bad_request"  # a request for an item that does not exist
    ACK_ACCEPTED = "ack_accepted"  # MAV_MISSION_ACCEPTED after every item was sent
    ACK_EARLY = "ack_early"  # MAV_MISSION_ACCEPTED before every item was requested
    ACK_REJECTED = "ack_rejected"  # any other MAV_MISSION_RESULT
    TIMEOUT = "timeout"  # deadline passed, retries left: resend
    GIVE_UP = "give_up"  # deadline passed or item re-requested with no retries left
    CANCEL = "cancel"  # our side abandons the transfer


_U, _UE = UploadState, UploadEvent
UPLOAD_TRANSITIONS: dict[UploadState, dict[UploadEvent, UploadState]] = {
    _U.IDLE: {_UE.START: _U.AWAIT_REQUEST},
    _U.AWAIT_REQUEST: {
        _UE.REQUEST: _U.SENDING,
        _UE.TIMEOUT: _U.AWAIT_REQUEST,
        _UE.ACK_ACCEPTED: _U.DONE,  # an empty mission needs no request
        _UE.ACK_EARLY: _U.FAILED,
        _UE.ACK_REJECTED: _U.FAILED,
        _UE.BAD_REQUEST: _U.FAILED,
        _UE.GIVE_UP: _U.FAILED,
        _UE.CANCEL: _U.FAILED,
    },
    _U.SENDING: {
        _UE.REQUEST: _U.SENDING,
        _UE.TIMEOUT: _U.SENDING,
        _UE.ACK_ACCEPTED: _U.DONE,
        _UE.ACK_EARLY: _U.FAILED,
        _UE.ACK_REJECTED: _U.FAILED,
        _UE.BAD_REQUEST: _U.FAILED,
        _UE.GIVE_UP: _U.FAILED,
        _UE.CANCEL: _U.FAILED,
    },
    _U.DONE: {},
    _U.FAILED: {},
}


class DownloadState(enum.Enum):
    IDLE = "idle"
    AWAIT_COUNT = "await_count"  # MISSION_REQUEST_LIST sent
    RECEIVING = "receiving"  # requesting items one by one
    DONE = "done"
    FAILED = "failed"


class DownloadEvent(enum.Enum):
    START = "start"
    COUNT = "count"  # MISSION_COUNT > 0
    COUNT_EMPTY = "count_empty"  # MISSION_COUNT == 0
    COUNT_REPEAT = "count_repeat"  # the same count again: our first request was lost
    COUNT_CHANGED = "count_changed"  # a different count mid-transfer
    ITEM = "item"  # the item we asked for, more to come
    ITEM_LAST = "item_last"  # the item we asked for, the last one
    ITEM_STALE = "item_stale"  # an item we did not ask for (repeat, reordered): ignored
    ACK = "ack"  # the vehicle aborts the download with a MISSION_ACK
    TIMEOUT = "timeout"
    GIVE_UP = "give_up"
    CANCEL = "cancel"


_D, _DE = DownloadState, DownloadEvent
DOWNLOAD_TRANSITIONS: dict[DownloadState, dict[DownloadEvent, DownloadState]] = {
    _D.IDLE: {_DE.START: _D.AWAIT_COUNT},
    _D.AWAIT_COUNT: {
        _DE.COUNT: _D.RECEIVING,
        _DE.COUNT_EMPTY: _D.DONE,
        _DE.ITEM_STALE: _D.AWAIT_COUNT,
        _DE.ACK: _D.FAILED,
        _DE.TIMEOUT: _D.AWAIT_COUNT,
        _DE.GIVE_UP: _D.FAILED,
        _DE.CANCEL: _D.FAILED,
    },
    _D.RECEIVING: {
        _DE.ITEM: _D.RECEIVING,
        _DE.ITEM_LAST: _D.DONE,
        _DE.ITEM_STALE: _D.RECEIVING,
        _DE.COUNT_REPEAT: _D.RECEIVING,
        _DE.COUNT_CHANGED: _D.FAILED,
        _DE.ACK: _D.FAILED,
        _DE.TIMEOUT: _D.RECEIVING,
        _DE.GIVE_UP: _D.FAILED,
        _DE.CANCEL: _D.FAILED,
    },
    _D.DONE: {},
    _D.FAILED: {},
}


# -- the machines -----------------------------------------------------------------------


class _Transfer:
    """What upload and download share: the table walk, the deadline and the retry budget."""

    NAME = "transfer"
    TABLE: dict[Any, dict[Any, Any]]  # state -> {event: next state}
    TABLE_EVENTS: type[UploadEvent] | type[DownloadEvent]
    state: UploadState | DownloadState

    def __init__(self, *, timeout: float, retries: int, mission_type: int) -> None:
        if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"timeout must be a finite number > 0, got {timeout!r}")
        if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
            raise ValueError(f"retries must be an integer >= 0, got {retries!r}")
        self.timeout = float(timeout)
        self.retries = retries
        self.mission_type = mission_type
        self.deadline: float | None = None  # when poll() has something to do
        self.failure: str | None = None  # why it FAILED
        self.result: str | None = None  # MAV_MISSION_RESULT name the vehicle sent, if any
        self.stats = TransferStats()
        self._attempts = 0  # resends since the last progress
        self._last: Action | None = None

    @property
    def finished(self) -> bool:
        return self.state.name in ("DONE", "FAILED")

    def _move(self, event: enum.Enum) -> None:
        try:
            self.state = self.TABLE[self.state][event]
        except KeyError:
            raise TransitionError(self.NAME, self.state.name, event.name) from None
        if self.finished:
            self.deadline = None

    def _send(self, action: Action, now: float) -> list[Action]:
        self._last = action
        self.deadline = now + self.timeout
        return [action]

    def _fail(self, event: enum.Enum, why: str) -> None:
        self._move(event)
        self.failure = why

    def _budget_left(self) -> bool:
        return self._attempts < self.retries

    def _retry(self, event: enum.Enum, now: float) -> list[Action]:
        """Resend the last message (a timeout or a repeated request)."""
        self._attempts += 1
        self.stats.retries += 1
        self._move(event)
        assert self._last is not None
        return self._send(self._last, now)

    def _give_up(self, event: enum.Enum, why: str) -> list[Action]:
        self._fail(event, f"{why} after {self.retries} retries of {self.timeout:g} s")
        return [SendAck(result=MissionResult.MAV_MISSION_OPERATION_CANCELLED, mission_type=self.mission_type)]

    def _stalled(self) -> str:
        """What the vehicle failed to send before the deadline (for the give-up message)."""
        raise NotImplementedError

    def poll(self, now: float) -> list[Action]:
        """Let time pass: resend the last message, or give up once the retries are spent."""
        if self.finished or self.deadline is None or now < self.deadline:
            return []
        self.stats.timeouts += 1
        if not self._budget_left():
            return self._give_up(self.TABLE_EVENTS.GIVE_UP, self._stalled())
        return self._retry(self.TABLE_EVENTS.TIMEOUT, now)

    def cancel(self, now: float) -> list[Action]:
        """Abandon the transfer (closing, or our caller was cancelled); tells the vehicle."""
        if self.finished or self.state.name == "IDLE":
            return []
        self._fail(self.TABLE_EVENTS.CANCEL, "cancelled by the companion")
        return [SendAck(result=MissionResult.MAV_MISSION_OPERATION_CANCELLED, mission_type=self.mission_type)]


class MissionUpload(_Transfer):
    """Uploads ``items`` (seq 0..n-1) to a vehicle that pulls them one by one."""

    NAME = "mission upload"
    TABLE = UPLOAD_TRANSITIONS
    TABLE_EVENTS = UploadEvent

    def __init__(
        self, items: Sequence[MissionItem], *, timeout: float, retries: int, mission_type: int = MAV_MISSION_TYPE_MISSION
    ) -> None:
        super().__init__(timeout=timeout, retries=retries, mission_type=mission_type)
        for i, item in enumerate(items):
            if item.seq != i or item.mission_type != mission_type:
                raise ValueError(f"item {i} has seq {item.seq} and mission_type {item.mission_type}: "
                                 f"items must be numbered 0..n-1 and all of mission_type {mission_type}")
        self.items = tuple(items)
        self.state = UploadState.IDLE
        self._requested: set[int] = set()

    def start(self, now: float) -> list[Action]:
        """Begin: send MISSION_COUNT."""
        self._move(UploadEvent.START)
        return self._send(SendCount(count=len(self.items), mission_type=self.mission_type), now)

    def receive_request(self, seq: int, now: float) -> list[Action]:
        """The vehicle asked for item ``seq`` (MISSION_REQUEST_INT or MISSION_REQUEST)."""
        if not 0 <= seq < len(self.items):
            self._fail(UploadEvent.BAD_REQUEST, f"vehicle requested item {seq} of a {len(self.items)}-item mission")
            return [SendAck(result=MissionResult.MAV_MISSION_INVALID_SEQUENCE, mission_type=self.mission_type)]
        if seq in self._requested:
            self.stats.duplicates += 1
            if not self._budget_left():
                return self._give_up(UploadEvent.GIVE_UP, f"vehicle kept requesting item {seq}")
            self._attempts += 1
            self.stats.retries += 1
        else:
            self._requested.add(seq)
            self._attempts = 0
        self._move(UploadEvent.REQUEST)
        return self._send(SendItem(item=self.items[seq]), now)

    def receive_ack(self, result: int, now: float) -> list[Action]:
        """The vehicle sent MISSION_ACK with ``result``."""
        if result != MissionResult.MAV_MISSION_ACCEPTED:
            self.stats.nacks += 1
            self.result = result_name(result)
            self._fail(UploadEvent.ACK_REJECTED, f"vehicle rejected the mission: {self.result}")
        elif len(self._requested) < len(self.items):
            missing = min(set(range(len(self.items))) - self._requested)
            self._fail(UploadEvent.ACK_EARLY, f"vehicle accepted the mission without requesting item {missing}")
        else:
            self._move(UploadEvent.ACK_ACCEPTED)
        return []

    def _stalled(self) -> str:
        if self.state is UploadState.AWAIT_REQUEST:
            return "no MISSION_REQUEST for MISSION_COUNT"
        return f"no MISSION_REQUEST or MISSION_ACK after item {self._last.item.seq}"  # type: ignore[union-attr]


class MissionDownload(_Transfer):
    """Downloads the vehicle's mission; ``items`` holds it once ``state`` is DONE."""

    NAME = "mission download"
    TABLE = DOWNLOAD_TRANSITIONS
    TABLE_EVENTS = DownloadEvent

    def __init__(self, *, timeout: float, retries: int, mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
        super().__init__(timeout=timeout, retries=retries, mission_type=mission_type)
        self.state = DownloadState.IDLE
        self.items: list[MissionItem] = []
        self.count: int | None = None

    def start(self, now: float) -> list[Action]:
        """Begin: send MISSION_REQUEST_LIST."""
        self._move(DownloadEvent.START)
        return self._send(SendRequestList(mission_type=self.mission_type), now)

    def _request_next(self, now: float) -> list[Action]:
        return self._send(SendRequest(seq=len(self.items), mission_type=self.mission_type), now)

    def receive_count(self, count: int, now: float) -> list[Action]:
        """The vehicle said how many items it holds."""
        if self.state is DownloadState.AWAIT_COUNT:
            self.count = count
            self._attempts = 0
            if count == 0:
                self._move(DownloadEvent.COUNT_EMPTY)
                return [SendAck(result=MissionResult.MAV_MISSION_ACCEPTED, mission_type=self.mission_type)]
            self._move(DownloadEvent.COUNT)
            return self._request_next(now)
        if count != self.count:
            self._fail(DownloadEvent.COUNT_CHANGED, f"vehicle changed the item count from {self.count} to {count}")
            return [SendAck(result=MissionResult.MAV_MISSION_OPERATION_CANCELLED, mission_type=self.mission_type)]
        self.stats.duplicates += 1
        if not self._budget_left():
            return self._give_up(DownloadEvent.GIVE_UP, f"vehicle kept repeating MISSION_COUNT {count}")
        return self._retry(DownloadEvent.COUNT_REPEAT, now)

    def receive_item(self, item: MissionItem, now: float) -> list[Action]:
        """The vehicle sent an item (MISSION_ITEM_INT, or MISSION_ITEM converted)."""
        expected = len(self.items)
        if self.state is DownloadState.AWAIT_COUNT or item.seq != expected or item.mission_type != self.mission_type:
            self.stats.duplicates += 1
            self._move(DownloadEvent.ITEM_STALE)
            return []
        self.items.append(item)
        self._attempts = 0
        if len(self.items) == self.count:
            self._move(DownloadEvent.ITEM_LAST)
            return [SendAck(result=MissionResult.MAV_MISSION_ACCEPTED, mission_type=self.mission_type)]
        self._move(DownloadEvent.ITEM)
        return self._request_next(now)

    def receive_ack(self, result: int, now: float) -> list[Action]:
        """The vehicle ended the download early with MISSION_ACK (it cannot serve it)."""
        self.stats.nacks += 1
        self.result = result_name(result)
        self._fail(DownloadEvent.ACK, f"vehicle aborted the download: {self.result}")
        return []

    def _stalled(self) -> str:
        if self.state is DownloadState.AWAIT_COUNT:
            return "no MISSION_COUNT for MISSION_REQUEST_LIST"
        return f"no MISSION_ITEM_INT {len(self.items)}"
