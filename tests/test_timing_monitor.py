"""Run-time monitoring: histograms for status, and broken assumptions logged as events."""

from __future__ import annotations

import json
import logging
import math

import pytest

from agentd.timing import TimingMonitor, default_network


def test_histograms_count_every_measurement() -> None:
    monitor = TimingMonitor(default_network(planning=2.0))
    for seconds in (0.4, 1.0, 1.9, 2.0):
        assert monitor.record("Planning", seconds)
    monitor.record("Safe-Path", 0.1)
    snap = monitor.snapshot()["intentions"]["Planning"]
    assert snap["count"] == 4 and snap["max_s"] == 2.0 and snap["over"] == 0
    assert snap["mean_s"] == pytest.approx(1.325)
    bounds = [b["le"] for b in snap["buckets"]]
    assert bounds[:5] == [0.5, 1.0, 1.5, 1.8, 2.0] and bounds[-1] == "+Inf"
    assert [b["count"] for b in snap["buckets"]][:5] == [1, 1, 0, 0, 2]
    assert monitor.snapshot()["intentions"]["SafePath"]["count"] == 1
    assert monitor.snapshot()["intentions"]["Broker"]["mean_s"] is None
    json.dumps(monitor.snapshot())  # plain data for the status queryable


def test_overrun_is_logged_as_assumption_violated(caplog: pytest.LogCaptureFixture) -> None:
    monitor = TimingMonitor(default_network(planning=2.0))
    with caplog.at_level(logging.WARNING, logger="agentd.timing"):
        assert not monitor.record("Planning", 2.5)
        assert monitor.record("Broker", 0.9)
    events = [r for r in caplog.records if getattr(r, "event", "") == "timing.assumption_violated"]
    assert len(events) == 1
    assert events[0].intention == "Planning" and events[0].measured_s == 2.5 and events[0].budget_s == 2.0  # type: ignore[attr-defined]
    assert monitor.violations == 1 and monitor.snapshot()["violations"] == 1
    buckets = {b["le"]: b["count"] for b in monitor.snapshot()["intentions"]["Planning"]["buckets"]}
    assert buckets[2.5] == 1 and sum(buckets.values()) == 1  # in (2.0, 2.5]


@pytest.mark.parametrize("strict,late", [(True, [10.0, 10.5]), (False, [10.5])])
def test_deadline_misses_follow_the_reading(strict: bool, late: list[float],
                                            caplog: pytest.LogCaptureFixture) -> None:
    monitor = TimingMonitor(default_network(strict=strict))
    with caplog.at_level(logging.WARNING, logger="agentd.timing"):
        results = {s: monitor.record_reaction(s) for s in (3.0, 9.99, 10.0, 10.5)}
    assert [s for s, ok in results.items() if not ok] == late
    assert monitor.misses == len(late) == monitor.snapshot()["deadline_misses"]
    assert [r.event for r in caplog.records] == ["timing.deadline_missed"] * len(late)  # type: ignore[attr-defined]
    assert monitor.snapshot()["reactions"]["count"] == 4


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_nonsense_measurements_are_rejected(bad: float) -> None:
    monitor = TimingMonitor(default_network())
    with pytest.raises(ValueError):
        monitor.record("Planning", bad)
    with pytest.raises(ValueError):
        monitor.record_reaction(bad)
    assert monitor.snapshot()["intentions"]["Planning"]["count"] == 0
