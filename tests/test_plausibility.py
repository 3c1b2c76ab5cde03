"""Plausibility of decoded peer messages (pure rules) and the rate-limited drop log."""

from __future__ import annotations

import logging

import pytest

from agentd.daemon.plausibility import (MAX_SKEW_WALL_S, RateLimitedLog, epoch_problem, member_problem,
                                        time_problem)


def test_times_must_be_on_the_mission_clock_within_the_skew():
    assert time_problem(100.0, now=100.0, speedup=1.0) is None
    assert time_problem(100.0 + MAX_SKEW_WALL_S, now=100.0, speedup=1.0) is None  # a peer's clock slightly ahead
    assert "ahead of ours" in time_problem(100.0 + MAX_SKEW_WALL_S + 0.1, now=100.0, speedup=1.0)
    assert time_problem(120.0, now=100.0, speedup=5.0) is None  # the skew is wall seconds: x speedup in mission time
    assert "before the mission clock" in time_problem(-1e300, now=100.0, speedup=1.0)
    assert "ahead" in time_problem(1e300, now=100.0, speedup=1.0)
    assert time_problem(float("nan"), now=100.0, speedup=1.0) is not None


def test_proposals_for_far_future_epochs_are_refused():
    assert epoch_problem(50, now=100.0, epoch_s=2.0, speedup=1.0) is None
    assert epoch_problem(54, now=100.0, epoch_s=2.0, speedup=1.0) is None  # within the skew and two epochs
    assert "ahead of ours (50)" in epoch_problem(55, now=100.0, epoch_s=2.0, speedup=1.0)
    assert epoch_problem(0, now=100.0, epoch_s=2.0, speedup=1.0) is None  # old ones are only stale


def test_only_mission_vehicles_are_peers():
    assert member_problem(2, frozenset({1, 2})) is None
    assert "not in the mission's vehicles (1, 2)" in member_problem(9, frozenset({1, 2}))
    assert member_problem(9, None) is None  # no mission yet: states still drive catch-up


def test_drop_warnings_are_rate_limited_per_kind_and_reason_and_say_how_many_were_suppressed(caplog):
    now = [0.0]
    rl = RateLimitedLog(logging.getLogger("t.drops"), every_s=5.0, clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="t.drops"):
        logged = [rl.warning("state", "bad_field", f"#{i}") for i in range(1000)]
        assert logged.count(True) == 1
        assert rl.warning("observation", "bad_field", "other kind")  # its own budget
        now[0] = 5.0
        assert rl.warning("state", "bad_field", "after the pause")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3
    assert "suppressed=0" in lines[0] and "suppressed=999 detail=after the pause" in lines[2]


def test_verifier_warnings_are_rate_limited_per_reason(tmp_path, caplog):
    from agentd.security import Verifier, generate_keypair, load_verify_keys
    from agentd.wire import MessageRejected

    generate_keypair(tmp_path / "keys")
    v = Verifier(load_verify_keys(tmp_path / "keys"), fleet="demo")
    with caplog.at_level(logging.WARNING, logger="agentd.security"):
        for _ in range(500):
            with pytest.raises(MessageRejected):
                v.verify(b"\xc1 garbage")
    assert v.counters["malformed"] == 500
    assert [r.reason for r in caplog.records if getattr(r, "event", None) == "security.rejected"] == ["malformed"]
