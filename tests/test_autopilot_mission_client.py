"""The sans-IO mission upload/download machines, driven by scripted vehicle messages."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agentd.autopilot.errors import TransitionError
from agentd.autopilot.items import MissionItem
from agentd.autopilot.mission_client import (
    DOWNLOAD_TRANSITIONS,
    UPLOAD_TRANSITIONS,
    DownloadState,
    MissionDownload,
    MissionResult,
    MissionUpload,
    SendAck,
    SendCount,
    SendItem,
    SendRequest,
    SendRequestList,
    UploadState,
)

ACCEPTED = MissionResult.MAV_MISSION_ACCEPTED
CANCELLED = MissionResult.MAV_MISSION_OPERATION_CANCELLED
T = 1.5


def items(n: int) -> list[MissionItem]:
    return [MissionItem(seq=i, frame=6, command=16, param1=float(i), x=475_000_000 + i, y=85_000_000, z=30.0)
            for i in range(n)]


def item_sent(actions: list) -> int:
    (action,) = actions
    assert isinstance(action, SendItem)
    return action.item.seq


# -- upload ----------------------------------------------------------------------------


def test_upload_happy_path_sends_count_then_each_requested_item_and_ends_on_accept() -> None:
    up = MissionUpload(items(3), timeout=T, retries=3)
    assert up.start(0.0) == [SendCount(count=3, mission_type=0)]
    assert up.state is UploadState.AWAIT_REQUEST and up.deadline == T
    assert [item_sent(up.receive_request(i, 0.1 * i)) for i in range(3)] == [0, 1, 2]
    assert up.receive_ack(ACCEPTED, 0.5) == []
    assert up.state is UploadState.DONE and up.finished and up.deadline is None
    assert up.stats.retries == up.stats.timeouts == 0


def test_lost_mission_request_makes_the_count_be_resent() -> None:
    up = MissionUpload(items(2), timeout=T, retries=3)
    up.start(0.0)
    assert up.poll(T - 0.01) == []  # not yet due
    assert up.poll(T) == [SendCount(count=2, mission_type=0)]
    assert up.stats.retries == 1 and up.stats.timeouts == 1 and up.deadline == 2 * T
    item_sent(up.receive_request(0, 2.0))
    item_sent(up.receive_request(1, 2.1))
    up.receive_ack(ACCEPTED, 2.2)
    assert up.state is UploadState.DONE


def test_silence_after_an_item_resends_that_item() -> None:
    up = MissionUpload(items(2), timeout=T, retries=3)
    up.start(0.0)
    up.receive_request(0, 0.1)
    assert item_sent(up.poll(0.1 + T)) == 0


def test_nack_is_a_failure_naming_the_mission_result() -> None:
    up = MissionUpload(items(2), timeout=T, retries=3)
    up.start(0.0)
    up.receive_request(0, 0.1)
    assert up.receive_ack(MissionResult.MAV_MISSION_NO_SPACE, 0.2) == []
    assert up.state is UploadState.FAILED
    assert up.result == "MAV_MISSION_NO_SPACE" and "MAV_MISSION_NO_SPACE" in up.failure
    assert up.stats.nacks == 1


def test_unknown_result_code_is_still_named() -> None:
    up = MissionUpload(items(1), timeout=T, retries=3)
    up.start(0.0)
    up.receive_ack(99, 0.1)
    assert up.result == "MAV_MISSION_RESULT(99)"


def test_duplicate_and_out_of_order_requests_are_answered_with_the_requested_item() -> None:
    up = MissionUpload(items(3), timeout=T, retries=3)
    up.start(0.0)
    assert item_sent(up.receive_request(0, 0.1)) == 0
    assert item_sent(up.receive_request(0, 0.2)) == 0  # our item 0 was lost
    assert item_sent(up.receive_request(2, 0.3)) == 2  # out of order: answer what was asked
    assert item_sent(up.receive_request(1, 0.4)) == 1
    up.receive_ack(ACCEPTED, 0.5)
    assert up.state is UploadState.DONE
    assert up.stats.duplicates == 1 and up.stats.retries == 1


def test_timeout_after_n_retries_fails_and_cancels_on_the_vehicle() -> None:
    up = MissionUpload(items(2), timeout=T, retries=3)
    up.start(0.0)
    now, sent = 0.0, []
    for _ in range(10):
        now += T
        sent += up.poll(now)
        if up.finished:
            break
    assert sent == [SendCount(count=2, mission_type=0)] * 3 + [SendAck(result=CANCELLED, mission_type=0)]
    assert up.state is UploadState.FAILED
    assert "no MISSION_REQUEST" in up.failure and "3 retries" in up.failure
    assert up.stats.timeouts == 4 and up.stats.retries == 3


def test_a_vehicle_that_keeps_asking_for_the_same_item_cannot_keep_us_forever() -> None:
    up = MissionUpload(items(3), timeout=T, retries=2)
    up.start(0.0)
    for step in range(100):
        out = up.receive_request(0, 0.01 * step)
        if up.finished:
            break
    assert step == 3  # first request + 2 allowed repeats, the 3rd repeat ends it
    assert up.state is UploadState.FAILED and "kept requesting item 0" in up.failure
    assert out == [SendAck(result=CANCELLED, mission_type=0)]


def test_progress_refills_the_retry_budget() -> None:
    up = MissionUpload(items(4), timeout=T, retries=1)
    now = 0.0
    up.start(now)
    for seq in range(4):  # every message is lost once, yet the upload succeeds
        now += T
        assert up.poll(now)
        item_sent(up.receive_request(seq, now))
    up.receive_ack(ACCEPTED, now)
    assert up.state is UploadState.DONE and up.stats.retries == 4


def test_request_for_a_missing_item_fails_with_invalid_sequence() -> None:
    up = MissionUpload(items(2), timeout=T, retries=3)
    up.start(0.0)
    out = up.receive_request(5, 0.1)
    assert out == [SendAck(result=MissionResult.MAV_MISSION_INVALID_SEQUENCE, mission_type=0)]
    assert up.state is UploadState.FAILED and "requested item 5" in up.failure


def test_accept_before_every_item_was_requested_is_a_failure() -> None:
    up = MissionUpload(items(3), timeout=T, retries=3)
    up.start(0.0)
    up.receive_request(0, 0.1)
    up.receive_ack(ACCEPTED, 0.2)
    assert up.state is UploadState.FAILED and "without requesting item 1" in up.failure


def test_empty_mission_is_count_zero_then_accept() -> None:
    up = MissionUpload([], timeout=T, retries=3)
    assert up.start(0.0) == [SendCount(count=0, mission_type=0)]
    up.receive_ack(ACCEPTED, 0.1)
    assert up.state is UploadState.DONE


def test_cancel_tells_the_vehicle_and_fails() -> None:
    up = MissionUpload(items(2), timeout=T, retries=3)
    assert up.cancel(0.0) == []  # not started: nothing to cancel
    up.start(0.0)
    assert up.cancel(0.1) == [SendAck(result=CANCELLED, mission_type=0)]
    assert up.state is UploadState.FAILED and up.cancel(0.2) == []


def test_illegal_moves_raise_naming_state_and_event() -> None:
    up = MissionUpload(items(1), timeout=T, retries=3)
    with pytest.raises(TransitionError, match="event REQUEST is not allowed in state IDLE"):
        up.receive_request(0, 0.0)
    up = MissionUpload(items(1), timeout=T, retries=3)
    up.start(0.0)
    up.receive_request(0, 0.1)
    up.receive_ack(ACCEPTED, 0.2)
    with pytest.raises(TransitionError, match="mission upload: event ACK_ACCEPTED is not allowed in state DONE"):
        up.receive_ack(ACCEPTED, 0.3)
    with pytest.raises(TransitionError, match="START"):
        up.start(0.4)
    assert up.poll(100.0) == []  # time passing is never an error


def test_constructor_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="numbered 0..n-1"):
        MissionUpload([items(2)[1]], timeout=T, retries=1)
    with pytest.raises(ValueError, match="timeout"):
        MissionUpload(items(1), timeout=0, retries=1)
    with pytest.raises(ValueError, match="retries"):
        MissionDownload(timeout=T, retries=-1)


def test_tables_list_every_state_and_terminal_states_accept_nothing() -> None:
    assert set(UPLOAD_TRANSITIONS) == set(UploadState)
    assert set(DOWNLOAD_TRANSITIONS) == set(DownloadState)
    assert UPLOAD_TRANSITIONS[UploadState.DONE] == UPLOAD_TRANSITIONS[UploadState.FAILED] == {}


# -- download --------------------------------------------------------------------------


def test_download_happy_path() -> None:
    want = items(2)
    down = MissionDownload(timeout=T, retries=3)
    assert down.start(0.0) == [SendRequestList(mission_type=0)]
    assert down.receive_count(2, 0.1) == [SendRequest(seq=0, mission_type=0)]
    assert down.receive_item(want[0], 0.2) == [SendRequest(seq=1, mission_type=0)]
    assert down.receive_item(want[1], 0.3) == [SendAck(result=ACCEPTED, mission_type=0)]
    assert down.state is DownloadState.DONE and down.items == want


def test_download_of_an_empty_mission_acks_the_count() -> None:
    down = MissionDownload(timeout=T, retries=3)
    down.start(0.0)
    assert down.receive_count(0, 0.1) == [SendAck(result=ACCEPTED, mission_type=0)]
    assert down.state is DownloadState.DONE and down.items == []


def test_download_retries_lost_list_request_and_lost_item() -> None:
    want = items(2)
    down = MissionDownload(timeout=T, retries=3)
    down.start(0.0)
    assert down.poll(T) == [SendRequestList(mission_type=0)]
    down.receive_count(2, 2.0)
    assert down.poll(2.0 + T) == [SendRequest(seq=0, mission_type=0)]
    down.receive_item(want[0], 4.0)
    down.receive_item(want[1], 4.1)
    assert down.state is DownloadState.DONE and down.stats.retries == 2


def test_stale_items_are_ignored_and_do_not_postpone_the_timeout() -> None:
    want = items(3)
    down = MissionDownload(timeout=T, retries=3)
    down.start(0.0)
    down.receive_count(3, 0.0)
    down.receive_item(want[0], 0.1)  # deadline now 0.1 + T
    assert down.receive_item(want[0], 0.5) == []  # duplicate
    assert down.receive_item(want[2], 1.0) == []  # ahead of what we asked
    assert down.stats.duplicates == 2
    assert down.poll(0.1 + T) == [SendRequest(seq=1, mission_type=0)]
    down.receive_item(want[1], 2.0)
    down.receive_item(want[2], 2.1)
    assert down.items == want


def test_repeated_count_re_requests_and_a_changed_count_fails() -> None:
    down = MissionDownload(timeout=T, retries=3)
    down.start(0.0)
    down.receive_count(2, 0.1)
    assert down.receive_count(2, 0.2) == [SendRequest(seq=0, mission_type=0)]
    assert down.receive_count(3, 0.3) == [SendAck(result=CANCELLED, mission_type=0)]
    assert down.state is DownloadState.FAILED and "from 2 to 3" in down.failure


def test_vehicle_ack_aborts_the_download_naming_the_result() -> None:
    down = MissionDownload(timeout=T, retries=3)
    down.start(0.0)
    down.receive_ack(MissionResult.MAV_MISSION_DENIED, 0.1)
    assert down.state is DownloadState.FAILED and "MAV_MISSION_DENIED" in down.failure


def test_download_gives_up_after_n_retries() -> None:
    down = MissionDownload(timeout=T, retries=2)
    down.start(0.0)
    down.receive_count(1, 0.0)
    outs = [down.poll(T * k) for k in range(1, 4)]
    assert outs[:2] == [[SendRequest(seq=0, mission_type=0)]] * 2
    assert outs[2] == [SendAck(result=CANCELLED, mission_type=0)]
    assert "no MISSION_ITEM_INT 0 after 2 retries" in down.failure


def test_download_illegal_moves_raise() -> None:
    down = MissionDownload(timeout=T, retries=2)
    with pytest.raises(TransitionError, match="state IDLE"):
        down.receive_item(items(1)[0], 0.0)
    down.start(0.0)
    down.receive_count(0, 0.0)
    with pytest.raises(TransitionError, match="mission download: event COUNT_CHANGED is not allowed in state DONE"):
        down.receive_count(1, 0.1)


# -- both machines against a lossy scripted vehicle ---------------------------------------


class LossyVehicle:
    """A minimal vehicle side of the protocol behind a channel that drops messages at random."""

    def __init__(self, rng: random.Random, loss: float, held: list[MissionItem]) -> None:
        self.rng, self.loss = rng, loss
        self.held = held
        self.received: list[MissionItem] = []
        self.expect = 0
        self.count = 0

    def deliver(self, actions: list) -> list[tuple[str, object]]:
        """Vehicle replies to what survives the channel (replies may be lost too)."""
        replies: list[tuple[str, object]] = []
        for a in actions:
            if self.rng.random() < self.loss:
                continue
            if isinstance(a, SendCount):
                self.count, self.expect, self.received = a.count, 0, []
                replies.append(("request", 0) if a.count else ("ack", ACCEPTED))
            elif isinstance(a, SendItem):
                if a.item.seq == self.expect:
                    self.received.append(a.item)
                    self.expect += 1
                replies.append(("request", self.expect) if self.expect < self.count else ("ack", ACCEPTED))
            elif isinstance(a, SendRequestList):
                replies.append(("count", len(self.held)))
            elif isinstance(a, SendRequest):
                replies.append(("item", self.held[a.seq]))
        return [r for r in replies if self.rng.random() >= self.loss]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), loss=st.floats(0.0, 0.6), n=st.integers(0, 6), retries=st.integers(0, 4))
def test_upload_and_download_always_end_in_bounded_time(seed: int, loss: float, n: int, retries: int) -> None:
    rng = random.Random(seed)
    want = items(n)
    for machine in (MissionUpload(want, timeout=T, retries=retries), MissionDownload(timeout=T, retries=retries)):
        vehicle = LossyVehicle(rng, loss, want)
        now, steps = 0.0, 0
        inbox = vehicle.deliver(machine.start(now))
        bound = (n + 2) * (retries + 1) * T
        while not machine.finished:
            steps += 1
            assert steps < 10_000
            if inbox:
                kind, value = inbox.pop(0)
                if isinstance(machine, MissionUpload):
                    out = machine.receive_request(value, now) if kind == "request" else machine.receive_ack(value, now)
                else:
                    out = machine.receive_count(value, now) if kind == "count" else machine.receive_item(value, now)
            else:
                now = machine.deadline
                out = machine.poll(now)
            inbox += vehicle.deliver(out)
        assert now <= bound
        if machine.state.name == "DONE":
            got = vehicle.received if isinstance(machine, MissionUpload) else machine.items
            assert got == want
        else:
            assert machine.failure
        if loss == 0.0:
            assert machine.state.name == "DONE"
