"""The largest Planning budget that keeps ``A[] not Perceptor.Error``, and the startup check.

Monotone search: a longer Planning never makes a reaction finish earlier (every
path through the network is a sequence, so each event on it moves later or stays),
hence "safe" is downward closed in the budget. The search first asks plain
arithmetic over the routing table (longest path) for a guess, then lets SPIN
decide at the guess and one tick above it; only if SPIN disagrees does it bisect
over ticks. Either way the answer is two SPIN verdicts: safe at the budget, unsafe
one tick above it (unless no budget is unsafe).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agentd.timing.errors import TimingError
from agentd.timing.exact import worst_path
from agentd.timing.network import IntentionNetwork
from agentd.timing.spin import Verdict, check, render_trace


@dataclass(frozen=True, kw_only=True)
class SearchResult:
    """The largest safe Planning budget, the verdict just above it, and what it cost."""

    budget_s: float  # math.inf when Planning is on no path that can miss the deadline
    budget_ticks: int | None
    safe: Verdict  # the verdict at budget_ticks
    boundary: Verdict | None  # the (unsafe) verdict at budget_ticks + 1, with its counterexample
    checks: int  # model checks run, cached or not
    seconds: float  # summed check time


def _planning(net: IntentionNetwork) -> str:
    return net.intention("Planning").name


def _at(net: IntentionNetwork, ticks: int) -> IntentionNetwork:
    return net.with_budget(_planning(net), net.seconds(ticks))


def worst_reaction_ticks(net: IntentionNetwork) -> float:
    """Longest stimulus-to-completion path through the table, ticks (inf: unbounded or stuck).

    The exact analysis of ``agentd.timing.exact``; here it is the first guess of
    the search, which SPIN then confirms or refutes.
    """
    return worst_path(net).ticks


def _in_time(net: IntentionNetwork, ticks: float) -> bool:
    return ticks < net.deadline_ticks if net.strict else ticks <= net.deadline_ticks


def _hint(net: IntentionNetwork) -> int:
    """Largest Planning ticks in [-1, deadline + 1] that the arithmetic says is in time."""
    lo, hi = -1, net.deadline_ticks + 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _in_time(net, worst_reaction_ticks(_at(net, mid))):
            lo = mid
        else:
            hi = mid
    return min(lo, net.deadline_ticks + 1)


def search_planning(net: IntentionNetwork) -> SearchResult:
    """Largest safe Planning budget: probe the arithmetic guess and the tick above, bisect if wrong."""
    verdicts: dict[int, Verdict] = {}
    top = net.deadline_ticks + 1  # a budget this long cannot be safe if Planning is on any path

    def safe(ticks: int) -> bool:
        if ticks not in verdicts:
            verdicts[ticks] = check(_at(net, ticks))
        return verdicts[ticks].safe

    def result(lo: int | None, hi: int | None) -> SearchResult:
        total = sum(v.seconds for v in verdicts.values())
        if lo is None:
            return SearchResult(budget_s=math.inf, budget_ticks=None, safe=verdicts[top], boundary=None,
                                checks=len(verdicts), seconds=total)
        return SearchResult(budget_s=net.seconds(lo), budget_ticks=lo, safe=verdicts[lo],
                            boundary=None if hi is None else verdicts[hi], checks=len(verdicts), seconds=total)

    guess = max(_hint(net), 0)
    if safe(guess):
        lo, hi = guess, min(guess + 1, top)
        if lo == top or (safe(hi) and safe(top)):
            return result(None, None)  # Planning cannot make any reaction late: no bound from here
        if safe(hi):
            lo, hi = hi, top
    else:
        if guess == 0 or not safe(0):
            zero = _at(net, 0)
            trace = render_trace(zero, verdicts[0].trace or [])
            raise TimingError(f"no Planning budget is safe, not even 0 s ({zero.describe()}):\n{trace}")
        lo, hi = 0, guess
    while hi - lo > 1:  # invariant: safe at lo, unsafe at hi
        mid = (lo + hi) // 2
        if safe(mid):
            lo = mid
        else:
            hi = mid
    return result(lo, hi)


def max_safe_planning(net: IntentionNetwork) -> float:
    """The largest Planning budget, seconds (a multiple of ``tick_s``), that never misses the deadline."""
    return search_planning(net).budget_s


def require_safe(net: IntentionNetwork) -> Verdict:
    """The verdict for ``net`` if it is safe; otherwise a TimingError that says what would be."""
    verdict = check(net)
    if verdict.safe:
        return verdict
    planning = net.intention("Planning")
    try:
        advice = f"the largest safe Planning budget for these figures is {max_safe_planning(net):g} s"
    except TimingError:
        advice = "no Planning budget is safe with these figures: lengthen the deadline or shorten the others"
    raise TimingError(
        f"refusing to start: Planning budget {planning.budget_s:g} s can miss the reaction deadline "
        f"({net.describe()}); {advice}. Counterexample:\n{render_trace(net, verdict.trace or [])}")
