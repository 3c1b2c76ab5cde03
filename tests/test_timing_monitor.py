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


# -- host pre-emption: over the budget only by the time the host did not run us ---------------


def test_an_overrun_made_up_by_the_run_queue_wait_is_host_preempted(caplog: pytest.LogCaptureFixture) -> None:
    monitor = TimingMonitor(default_network(planning=2.0, broker=1.0))
    with caplog.at_level(logging.WARNING, logger="agentd.timing"):
        # 1.4 s wall over a 1 s budget, 0.5 s of it runnable but not running: 0.9 s with a CPU
        assert monitor.record("Broker", 1.4, waited_s=0.5, cpu_s=0.85)
    events = [r for r in caplog.records if getattr(r, "event", "") == "timing.host_preempted"]
    assert len(events) == 1 and not [r for r in caplog.records if r.event == "timing.assumption_violated"]  # type: ignore[attr-defined]
    e = events[0]
    assert (e.intention, e.measured_s, e.waited_s, e.budget_s) == ("Broker", 1.4, 0.5, 1.0)  # type: ignore[attr-defined]
    assert "timing.host_preempted intention=Broker measured_s=1.400000 waited_s=0.500000 budget_s=1.000000" in e.getMessage()
    snap = monitor.snapshot()
    assert snap["violations"] == 0 and monitor.violations == 0
    assert snap["host_preempted"] == 1 == monitor.host_preempted
    broker = snap["intentions"]["Broker"]
    assert broker["host_preempted"] == 1 and broker["over"] == 0
    assert broker["max_s"] == 1.4  # the wall-time histogram still shows the run as measured
    assert broker["wait"]["count"] == 1 and broker["wait"]["max_s"] == 0.5
    assert broker["cpu"]["max_s"] == 0.85
    json.dumps(snap)


def test_an_overrun_even_without_the_wait_stays_a_violation(caplog: pytest.LogCaptureFixture) -> None:
    monitor = TimingMonitor(default_network(planning=2.0, broker=1.0))
    with caplog.at_level(logging.WARNING, logger="agentd.timing"):
        assert not monitor.record("Broker", 1.4, waited_s=0.3)  # 1.1 s with a CPU: over the 1 s budget
        assert not monitor.record("Broker", 1.4)  # no wait known: judged on wall time
    assert [r.event for r in caplog.records] == ["timing.assumption_violated"] * 2  # type: ignore[attr-defined]
    assert caplog.records[0].waited_s == 0.3 and caplog.records[1].waited_s is None  # type: ignore[attr-defined]
    snap = monitor.snapshot()
    assert snap["violations"] == 2 and snap["host_preempted"] == 0
    assert snap["intentions"]["Broker"]["wait_unknown"] == 1 and snap["intentions"]["Broker"]["wait"]["count"] == 1


def test_within_budget_is_neither_whatever_the_wait() -> None:
    monitor = TimingMonitor(default_network(planning=2.0, broker=1.0))
    assert monitor.record("Broker", 1.0, waited_s=0.9)
    assert monitor.violations == 0 and monitor.host_preempted == 0
    assert monitor.snapshot()["intentions"]["Broker"]["wait"]["sum_s"] == 0.9


def test_a_wait_longer_than_the_run_counts_as_the_run() -> None:
    # a wait can only be part of the run; a larger figure (clock skew between the two sources) is capped
    monitor = TimingMonitor(default_network(planning=2.0, broker=1.0))
    assert monitor.record("Broker", 1.5, waited_s=2.0)
    assert monitor.snapshot()["intentions"]["Broker"]["wait"]["max_s"] == 1.5


def test_host_preempted_warnings_are_rate_limited_but_all_counted(caplog: pytest.LogCaptureFixture) -> None:
    now = [100.0]
    monitor = TimingMonitor(default_network(planning=2.0, broker=1.0), clock=lambda: now[0],
                            preempted_log_interval_s=10.0)
    with caplog.at_level(logging.WARNING, logger="agentd.timing"):
        for t in (100.0, 101.0, 105.0, 110.5, 111.0):
            now[0] = t
            assert monitor.record("Broker", 1.2, waited_s=0.5)
        assert monitor.record("Planning", 2.5, waited_s=1.0)  # another intention has its own limit
    logged = [r for r in caplog.records if r.event == "timing.host_preempted"]  # type: ignore[attr-defined]
    assert [(r.intention, r.suppressed, r.total) for r in logged] == [  # type: ignore[attr-defined]
        ("Broker", 0, 1), ("Broker", 2, 4), ("Planning", 0, 1)]
    assert monitor.host_preempted == 6 and monitor.snapshot()["intentions"]["Broker"]["host_preempted"] == 5


@pytest.mark.parametrize("bad", [-0.1, math.nan, math.inf])
def test_nonsense_waits_are_rejected(bad: float) -> None:
    monitor = TimingMonitor(default_network())
    with pytest.raises(ValueError):
        monitor.record("Planning", 0.1, waited_s=bad)
    with pytest.raises(ValueError):
        monitor.record("Planning", 0.1, cpu_s=bad)
