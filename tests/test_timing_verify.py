"""SPIN reproduces section 4 of the paper, and the verdict moves the right way with the figures.

These tests need SPIN and gcc. They fail (never skip) when SPIN is missing:
`make setup` and `.ci/run` install the Debian package.
"""

from __future__ import annotations

import math
import shutil

import pytest

import agentd.timing.search as search_module
from agentd.timing import (
    IntentionNetwork,
    TimingError,
    check,
    default_network,
    max_safe_planning,
    render_trace,
    require_safe,
    search_planning,
)
from agentd.timing.search import worst_reaction_ticks


def test_spin_and_gcc_are_installed() -> None:
    assert shutil.which("spin"), "SPIN is missing: apt-get install spin (make setup does it)"
    assert shutil.which("gcc"), "gcc is missing: apt-get install gcc"


def test_paper_largest_safe_planning_is_2() -> None:
    result = search_planning(default_network())
    assert result.budget_s == 2.0
    assert result.safe.safe and result.safe.trace is None
    assert result.boundary is not None and not result.boundary.safe  # 3 misses under the strict reading
    assert max_safe_planning(default_network(planning=7)) == 2.0  # the searched budget is ignored


def test_paper_planning_4_misses_the_deadline_with_a_timed_trace() -> None:
    net = default_network(planning=4)
    verdict = check(net)
    assert not verdict.safe and verdict.states > 0 and verdict.trace
    steps = [(s.tick, s.process, s.event) for s in verdict.trace]
    assert steps[0] == (0, "Perceptor", "stimulus")
    assert steps[-1][1:] == ("Perceptor", "deadline_missed") and steps[-1][0] >= 10
    assert all(a[0] <= b[0] for a, b in zip(steps, steps[1:]))  # time only moves forward
    # The worst path: Safe-Path finds nothing, Planning runs, Broker replans once, Planning again.
    handoffs = [(s.process, s.event) for s in verdict.trace if s.channel and s.process != "Perceptor"]
    assert handoffs == [("Reactive", "critical"), ("SafePath", "none_safe"), ("Planning", "done"),
                        ("Broker", "invalid")]
    text = render_trace(net, verdict.trace)
    assert "DEADLINE MISSED" in text and "Planning was still running (started t=7 s" in text


def test_non_strict_reading_allows_3_and_still_refutes_4() -> None:
    loose = default_network(strict=False)
    assert max_safe_planning(loose) == 3.0
    assert check(loose.with_planning(3)).safe and not check(default_network(planning=3)).safe
    assert not check(loose.with_planning(4)).safe


def test_without_urgency_no_budget_is_safe() -> None:
    lazy = default_network(planning=0, urgent=False)
    verdict = check(lazy)
    assert not verdict.safe
    assert "handoff delayed" in render_trace(lazy, verdict.trace or [])
    with pytest.raises(TimingError, match="no Planning budget is safe"):
        max_safe_planning(lazy)


def _worst(br: int, sp: int, bk: int, replans: int, p: int) -> int:
    """The hand-computed worst path: Reactive, Safe-Path, then (Planning, Broker) once per try."""
    return br + sp + (replans + 1) * (p + bk)


@pytest.mark.parametrize("deadline,br,sp,bk,replans,strict", [
    (12, 1, 1, 1, 1, True),   # a longer deadline grants more Planning
    (10, 3, 1, 1, 1, True),   # a slower belief revision grants less
    (10, 1, 1, 2, 1, True),   # a slower Broker counts twice
    (10, 1, 1, 1, 0, True),   # no replan: Planning runs once
    (10, 1, 1, 1, 2, True),   # two replans: Planning runs three times
    (15, 2, 3, 1, 1, False),
])
def test_largest_budget_follows_the_figures(deadline: int, br: int, sp: int, bk: int, replans: int,
                                            strict: bool) -> None:
    net = default_network(deadline=deadline, br_time=br, safe_path=sp, broker=bk, max_replans=replans,
                          strict=strict)
    in_time = (lambda t: t < deadline) if strict else (lambda t: t <= deadline)
    expected = max(p for p in range(deadline + 1) if in_time(_worst(br, sp, bk, replans, p)))
    assert max_safe_planning(net) == expected


def test_verdict_flips_at_the_right_figure() -> None:
    # Planning 2: the worst reaction takes 1+1+2+1+2+1 = 8 ticks.
    assert check(default_network(deadline=9)).safe
    assert not check(default_network(deadline=8)).safe  # strict: completing at 8 misses 8
    assert check(default_network(deadline=8, strict=False)).safe
    assert check(default_network(br_time=2)).safe
    assert not check(default_network(br_time=3)).safe


def test_tick_granularity_refines_the_budget() -> None:
    # Half-second ticks: 4 s of other work, so 2 * P < 6 s, P = 2.5 s is the last safe multiple.
    net = default_network(tick_s=0.5)
    assert max_safe_planning(net) == 2.5
    fine = default_network(planning=0.5, tick_s=0.05)
    assert fine.budget_ticks("Planning") == 10 and check(fine).safe


def test_search_bisects_when_the_arithmetic_guess_is_wrong(monkeypatch: pytest.MonkeyPatch) -> None:
    # The guess only saves model checks; SPIN's verdicts decide. Force bad guesses both ways.
    for wrong in (0, 9):
        monkeypatch.setattr(search_module, "_hint", lambda net, wrong=wrong: wrong)
        result = search_planning(default_network())
        assert result.budget_s == 2.0 and result.checks > 2


def test_arithmetic_worst_path_matches_spin_boundary() -> None:
    net = default_network()
    assert worst_reaction_ticks(net) == 8
    assert worst_reaction_ticks(default_network(urgent=False)) == math.inf


def test_planning_off_every_path_has_no_bound() -> None:
    base = default_network()
    # Planning stays declared, but no row of the table triggers it any more.
    net = IntentionNetwork(deadline_s=10, handoffs=tuple(h for h in base.handoffs if h.channel != "planning"))
    assert max_safe_planning(net) == math.inf


def test_require_safe_refuses_an_unsafe_budget_clearly() -> None:
    assert require_safe(default_network(planning=2)).safe
    with pytest.raises(TimingError) as info:
        require_safe(default_network(planning=2.5))
    message = str(info.value)
    assert "Planning budget 2.5 s" in message and "largest safe Planning budget" in message
    assert "2 s" in message and "DEADLINE MISSED" in message


def test_each_check_stays_small() -> None:
    """The state space stays small (its time is measured by bench/bench_verify.py, not asserted here)."""
    verdict = check(default_network(planning=2), cache=False)
    assert verdict.safe and verdict.states < 1000
    fine = check(default_network(planning=2, tick_s=0.01), cache=False)
    assert fine.safe and fine.states < 20000
