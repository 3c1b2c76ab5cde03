"""The status table: every column from a full status dict, flags, and no crash on odd values."""

from __future__ import annotations

from gcs.status import headline, render_table


def test_flags_show_recall_low_fuel_link_loss_and_failed_peers():
    s = {"vehicle": 3, "mode": "AUTO.RTL", "active_intention": "safe_path", "committed": None, "fuel": 9.96,
         "position": [120.4, -3.6], "alt": 59.7, "epoch": 41, "recalled": True, "low_fuel": True, "link_ok": False,
         "failures": [1, 4], "counters": {"deadline_misses": 0, "assumption_violated": 1, "host_preempted": 9,
                                          "dropped_messages": 12, "rounds_timed_out": 5, "incomplete": 7},
         "stalled": True, "links": {"1": {"delay_ms_p99": 48.2, "rtt_ms_p50": 101.0},
                                    "2": {"delay_ms_p99": 120.6, "rtt_ms_p50": None}, "4": "odd"}}
    header, row = render_table([s]).splitlines()
    assert header.split()[7:15] == ["DL-MISSES", "VIOL", "PREEMPT", "DROPPED", "RND-TIMEOUTS", "INCOMPLETE", "LINK",
                                    "RTT"]
    assert row.split() == ["3", "AUTO.RTL", "safe_path", "-", "10.0", "120,-4", "@60m", "41", "0", "1", "9", "12", "5",
                           "7", "121ms", "101ms", "-", "STALLED", "RTL", "LOW-FUEL", "NO-LINK", "lost:1,4"]


def test_odd_values_are_shown_not_trusted():
    odd = {"vehicle": "x", "fuel": float("nan"), "position": ["a", None], "epoch": 2.5, "alt": True,
           "counters": {"deadline_misses": "many"}}
    rows = render_table([odd, {"vehicle": 1}]).splitlines()
    assert rows[1].split()[0] == "1"  # numeric ids first
    assert rows[2].split()[:8] == ["x", "-", "-", "-", "nan", "a,-", "2.5", "many"]


def test_headline_counts_missions():
    assert headline([], "demo") == "fleet demo: no vehicle answered"
    assert headline([{"mission": "m", "revision": 2}], "demo") == "fleet demo: 1 vehicle; mission m rev 2 ×1"
