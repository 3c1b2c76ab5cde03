"""The vehicle side of the MAVLink mission protocol, as a sans-IO state machine.

Theory of operation
-------------------
The machine is in one of three states: IDLE, RECEIVING (an upload from one
counterpart is under way) or SENDING (a download to one counterpart is under
way). A counterpart is the transport address plus the MAVLink system and
component of whoever started the operation; replies go to it alone, addressed
to its system/component. Every incoming mission message becomes one
``Event``, and ``_TRANSITIONS`` below maps each (state, event) pair to the
method that handles it: the whole protocol can be read in that one table.

Before the table is consulted, two guards apply (mavlink.io "Mission Protocol"):
- a mission_type other than MAV_MISSION_TYPE_MISSION (fence, rally) is answered
  with MAV_MISSION_UNSUPPORTED, mission_type echoed, and changes nothing;
  MISSION_CLEAR_ALL with MAV_MISSION_TYPE_ALL clears the mission;
- while an upload is under way, a request from anyone else is answered with
  MAV_MISSION_DENIED and the upload carries on; a download blocks no one
  (reads do not conflict, and many ground stations never ACK a download):
  while SENDING, a stranger's message is handled as if the machine were IDLE,
  so a stranger's upload or clear ends the download.

Rules kept from the specification:
- an upload replaces the stored mission only when its last item is accepted;
  any error, a cancel from the peer or running out of retries leaves the old
  mission as it was;
- items must arrive in order: a duplicate of an item already received is
  dropped, an item from further ahead is dropped and the expected one is
  re-requested (both recoverable, not errors); an item numbered beyond the
  announced count is MAV_MISSION_INVALID_SEQUENCE;
- a missing item is re-requested after ``item_timeout``; after ``retries``
  re-requests the upload is cancelled with MAV_MISSION_OPERATION_CANCELLED;
- a download serves item requests in any order (MAVProxy asks for several at
  once) and ends on the peer's MISSION_ACK, or silently after
  ``retries × list_timeout`` without a request;
- MISSION_REQUEST (deprecated) is answered with MISSION_ITEM_INT, and
  MISSION_ITEM (deprecated) is accepted on upload like MISSION_ITEM_INT.

Time is passed in (seconds, any base: the vehicle passes mission time and
scales the timeouts by its speedup so that they stay wall-clock timeouts).
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable, Hashable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink

from sitl.vehicle.mission_item import MissionItem, item_from_message

log = logging.getLogger("sitl.mission")

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
ALL_TYPES = mavlink.MAV_MISSION_TYPE_ALL

Outgoing = tuple[mavlink.MAVLink_message, Hashable]
Validator = Callable[[MissionItem], int]


class State(enum.Enum):
    IDLE = "idle"
    RECEIVING = "receiving"
    SENDING = "sending"


class Event(enum.Enum):
    COUNT = "MISSION_COUNT"
    ITEM = "MISSION_ITEM_INT"
    REQUEST = "MISSION_REQUEST_INT"
    REQUEST_LIST = "MISSION_REQUEST_LIST"
    ACK = "MISSION_ACK"
    CLEAR_ALL = "MISSION_CLEAR_ALL"
    TIMEOUT = "timeout"


_EVENT_OF_TYPE = {
    "MISSION_COUNT": Event.COUNT,
    "MISSION_ITEM_INT": Event.ITEM,
    "MISSION_ITEM": Event.ITEM,
    "MISSION_REQUEST_INT": Event.REQUEST,
    "MISSION_REQUEST": Event.REQUEST,
    "MISSION_REQUEST_LIST": Event.REQUEST_LIST,
    "MISSION_ACK": Event.ACK,
    "MISSION_CLEAR_ALL": Event.CLEAR_ALL,
}

#: The message types this machine consumes.
MESSAGE_TYPES = frozenset(_EVENT_OF_TYPE)

_TRANSITIONS: dict[tuple[State, Event], str] = {
    (State.IDLE, Event.COUNT): "_start_upload",
    (State.IDLE, Event.ITEM): "_stray_item",  # no upload: INVALID_SEQUENCE (or re-ACK a late duplicate)
    (State.IDLE, Event.REQUEST): "_send_item",  # implicit read of the stored mission
    (State.IDLE, Event.REQUEST_LIST): "_start_download",
    (State.IDLE, Event.ACK): "_ignore",
    (State.IDLE, Event.CLEAR_ALL): "_clear",
    (State.IDLE, Event.TIMEOUT): "_ignore",
    (State.RECEIVING, Event.COUNT): "_start_upload",  # the uploader starts over
    (State.RECEIVING, Event.ITEM): "_receive_item",
    (State.RECEIVING, Event.REQUEST): "_nack_sequence",
    (State.RECEIVING, Event.REQUEST_LIST): "_start_download",  # upload abandoned, old mission kept
    (State.RECEIVING, Event.ACK): "_cancelled_by_peer",
    (State.RECEIVING, Event.CLEAR_ALL): "_clear",
    (State.RECEIVING, Event.TIMEOUT): "_rerequest",
    (State.SENDING, Event.COUNT): "_start_upload",
    (State.SENDING, Event.ITEM): "_nack_sequence",
    (State.SENDING, Event.REQUEST): "_send_item",
    (State.SENDING, Event.REQUEST_LIST): "_start_download",
    (State.SENDING, Event.ACK): "_finish_download",
    (State.SENDING, Event.CLEAR_ALL): "_clear",
    (State.SENDING, Event.TIMEOUT): "_abandon_download",
}


@dataclass(frozen=True, kw_only=True)
class Counterpart:
    """Who an operation is with: transport address and MAVLink identity."""

    peer: Hashable
    system: int
    component: int


@dataclass(frozen=True, kw_only=True)
class Timing:
    """Protocol timeouts (seconds) and retry count; defaults are the spec's recommendations."""

    item_timeout: float = 0.25
    list_timeout: float = 1.5
    retries: int = 5

    def __post_init__(self) -> None:
        for name in ("item_timeout", "list_timeout"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")

    def scaled(self, factor: float) -> Timing:
        """The same timing in a clock that runs ``factor`` times faster."""
        return replace(self, item_timeout=self.item_timeout * factor, list_timeout=self.list_timeout * factor)


@dataclass(frozen=True, kw_only=True)
class Outcome:
    """What one step produced: messages to send and whether the stored mission changed."""

    out: tuple[Outgoing, ...] = ()
    mission_changed: bool = False


class MissionProtocol:
    """Mission upload/download/clear for one vehicle; feed it messages and ticks."""

    def __init__(self, *, system: int, component: int, validator: Validator,
                 capacity: int = 500, timing: Timing = Timing()) -> None:
        self.system = system
        self.component = component
        self.capacity = capacity
        self.timing = timing
        self._validate = validator
        self.mission: tuple[MissionItem, ...] = ()
        self.current_seq = 0  # set by the vehicle; flags the current item in downloads
        self.state = State.IDLE
        self._with: Counterpart | None = None
        self._count = 0
        self._received: list[MissionItem] = []
        self._retries = 0
        self._deadline = math.inf
        self._last_upload: tuple[Counterpart, int, float] | None = None  # for re-ACKing a late duplicate
        self._out: list[Outgoing] = []
        self._changed = False

    # -- entry points ---------------------------------------------------------------

    def handle(self, msg: mavlink.MAVLink_message, peer: Hashable, now: float) -> Outcome:
        """Process one incoming mission message from ``peer``."""
        event = _EVENT_OF_TYPE.get(msg.get_type())
        if event is None:
            return Outcome()
        who = Counterpart(peer=peer, system=msg.get_srcSystem(), component=msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        if mission_type != MISSION and not (event is Event.CLEAR_ALL and mission_type == ALL_TYPES):
            if event is not Event.ACK:
                log.info("mission.unsupported_type type=%s mission_type=%d", msg.get_type(), mission_type)
                self._ack(who, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return self._flush()
        state = self.state
        if state is not State.IDLE and who != self._with:
            if state is State.RECEIVING:
                if event is not Event.ACK:
                    log.info("mission.denied busy=%s with=%s from=%s", state.value, self._with, who)
                    self._ack(who, mavlink.MAV_MISSION_DENIED)
                return self._flush()
            state = State.IDLE  # a download never blocks anyone: treat the stranger as if we were idle
        getattr(self, _TRANSITIONS[(state, event)])(who, msg, now)
        return self._flush()

    def tick(self, now: float) -> Outcome:
        """Fire the pending timeout, if its deadline has passed."""
        if now >= self._deadline:
            assert self._with is not None
            getattr(self, _TRANSITIONS[(self.state, Event.TIMEOUT)])(self._with, None, now)
        return self._flush()

    # -- transitions ------------------------------------------------------------------

    def _ignore(self, who: Counterpart, msg: object, now: float) -> None:
        pass

    def _start_upload(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        count = int(msg.count)
        if count > self.capacity:
            log.info("mission.rejected reason=no_space count=%d capacity=%d", count, self.capacity)
            self._fail(who, mavlink.MAV_MISSION_NO_SPACE)
        elif count == 0:
            self._to_idle()
            self._store((), who)
        else:
            self.state, self._with, self._count = State.RECEIVING, who, count
            self._received, self._retries = [], 0
            self._request(0, now)

    def _receive_item(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        seq = int(msg.seq)
        expected = len(self._received)
        if seq >= self._count:
            log.info("mission.rejected reason=sequence seq=%d count=%d", seq, self._count)
            self._fail(who, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        if seq < expected:
            return  # a duplicate of an item we hold: drop it, the request for the next is out
        if seq > expected:
            self._request(expected, now)  # out of order: drop it, ask again for the one we need
            return
        item, code = item_from_message(msg)
        if item is not None:
            code = self._validate(item)
        if item is None or code != mavlink.MAV_MISSION_ACCEPTED:
            log.info("mission.rejected reason=item seq=%d result=%d", seq, code)
            self._fail(who, code)
            return
        self._received.append(item)
        self._retries = 0
        if len(self._received) < self._count:
            self._request(len(self._received), now)
            return
        items = tuple(self._received)
        self._to_idle()
        self._store(items, who)
        self._last_upload = (who, len(items), now + self.timing.list_timeout)

    def _rerequest(self, who: Counterpart, msg: object, now: float) -> None:
        self._retries += 1
        if self._retries > self.timing.retries:
            log.info("mission.upload_cancelled reason=timeout have=%d of=%d", len(self._received), self._count)
            self._fail(who, mavlink.MAV_MISSION_OPERATION_CANCELLED)
        else:
            self._request(len(self._received), now)

    def _cancelled_by_peer(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        log.info("mission.upload_cancelled reason=peer result=%d", msg.type)
        self._to_idle()

    def _start_download(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        self._to_idle()
        self._send(who, mavlink.MAVLink_mission_count_message(who.system, who.component, len(self.mission), MISSION))
        if self.mission:
            self.state, self._with = State.SENDING, who
            self._deadline = now + self.timing.list_timeout * max(1, self.timing.retries)

    def _send_item(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        seq = int(msg.seq)
        if seq >= len(self.mission):
            self._fail(who, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        item = self.mission[seq]
        self._send(who, item.to_message(who.system, who.component, current=seq == self.current_seq))
        if self.state is State.SENDING:
            self._deadline = now + self.timing.list_timeout * max(1, self.timing.retries)

    def _finish_download(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        self._to_idle()

    def _abandon_download(self, who: Counterpart, msg: object, now: float) -> None:
        log.info("mission.download_abandoned reason=timeout")
        self._to_idle()

    def _clear(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        self._to_idle()
        self._store((), who)

    def _stray_item(self, who: Counterpart, msg: mavlink.MAVLink_message, now: float) -> None:
        last = self._last_upload
        if last is not None and last[0] == who and int(msg.seq) == last[1] - 1 and now <= last[2]:
            self._ack(who, mavlink.MAV_MISSION_ACCEPTED)  # our ACK was lost: say it again
        else:
            self._nack_sequence(who, msg, now)

    def _nack_sequence(self, who: Counterpart, msg: object, now: float) -> None:
        self._fail(who, mavlink.MAV_MISSION_INVALID_SEQUENCE)

    # -- helpers ----------------------------------------------------------------------

    def _store(self, items: tuple[MissionItem, ...], who: Counterpart) -> None:
        self.mission = items
        self._changed = True
        log.info("mission.accepted count=%d from=%d/%d", len(items), who.system, who.component)
        self._ack(who, mavlink.MAV_MISSION_ACCEPTED)

    def _fail(self, who: Counterpart, result: int) -> None:
        """Send an error ACK; an error ends whatever operation was under way."""
        self._to_idle()
        self._ack(who, result)

    def _request(self, seq: int, now: float) -> None:
        who = self._with
        assert who is not None
        self._send(who, mavlink.MAVLink_mission_request_int_message(who.system, who.component, seq, MISSION))
        self._deadline = now + self.timing.item_timeout

    def _ack(self, who: Counterpart, result: int, mission_type: int = MISSION) -> None:
        self._send(who, mavlink.MAVLink_mission_ack_message(who.system, who.component, result, mission_type))

    def _send(self, who: Counterpart, msg: mavlink.MAVLink_message) -> None:
        self._out.append((msg, who.peer))

    def _to_idle(self) -> None:
        self.state, self._with, self._deadline = State.IDLE, None, math.inf
        self._received = []

    def _flush(self) -> Outcome:
        outcome = Outcome(out=tuple(self._out), mission_changed=self._changed)
        self._out, self._changed = [], False
        return outcome
