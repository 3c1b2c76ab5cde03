"""The exact timing analysis in pure Python: what SPIN decides, without a model checker on board.

Theory of operation. Under the urgent reading (docs/TIMING.md) a reaction is a
path through the routing table: the token leaves the Perceptor, each intention
on the path holds it for exactly its budget (in ticks), and no choice depends on
time. The worst case is therefore the longest path from the stimulus to
``reaction_completed`` in the graph whose nodes are (intention, replans used):
the outcomes are the adversary's choices, the Broker's replan guard the only
state. It is a finite graph; a reachable cycle means a reaction that can go on
forever, and an intention with no enabled outcome holds the token until the
deadline passes. Both are unbounded (``inf``). Without urgency a handoff may
wait forever, so nothing is safe. A reaction is in time iff its worst path ends
before the deadline (strict: ``< deadline``) or at it (non-strict: ``<=``).

The one reading where this is more cautious than SPIN: a cycle that takes no
time at all (zero-budget intentions handing the token round) is a reaction that
never completes, which SPIN's safety check does not see; this analysis calls it
unsafe. tests/test_timing_exact.py checks the verdict and the largest safe
Planning budget against SPIN on many generated networks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from agentd.timing.errors import TimingError
from agentd.timing.network import COMPLETED, STIMULUS, Guard, IntentionNetwork


@dataclass(frozen=True, kw_only=True)
class WorstPath:
    """The longest reaction: its length in ticks and the steps taken (intention, outcome, tick at its end)."""

    ticks: float  # math.inf when a reaction can last forever
    steps: tuple[tuple[str, str, int], ...]
    why: str = ""  # for an unbounded one: the loop, the stuck intention, or the non-urgent reading


def worst_path(net: IntentionNetwork) -> WorstPath:
    """The longest stimulus-to-completion path through ``net``'s routing table, in ticks."""
    if not net.urgent:
        return WorstPath(ticks=math.inf, steps=(), why="non-urgent reading: any handoff may wait forever")
    start = next(i.name for i in net.intentions if i.trigger == STIMULUS)
    best: dict[tuple[str, int], tuple[float, tuple[str, str, int] | None, tuple[str, int] | None, str]] = {}
    on_path: set[tuple[str, int]] = set()

    def longest(node: tuple[str, int]) -> float:
        """Ticks from ``node`` starting to the completion, remembering the worst choice in ``best``."""
        if node in best:
            return best[node][0]
        name, replans = node
        if node in on_path:
            best_loop = (math.inf, None, None, f"{name} can be reached again within one reaction (a loop)")
            best[node] = best_loop
            return math.inf
        on_path.add(node)
        worst: tuple[float, tuple[str, str, int] | None, tuple[str, int] | None, str] = (
            math.inf, None, None, f"{name} has no enabled outcome after {replans} replan(s): it holds the token")
        rest_best = -math.inf
        for h in net.outcomes(name):
            if h.guard is Guard.REPLAN_LEFT and replans >= net.max_replans:
                continue
            if h.guard is Guard.NO_REPLAN_LEFT and replans < net.max_replans:
                continue
            nxt = None if h.channel == COMPLETED else (net.target(h.channel), replans + (h.guard is Guard.REPLAN_LEFT))
            rest = 0.0 if nxt is None else longest(nxt)
            if rest > rest_best:
                why = "" if nxt is None else best[nxt][3]
                rest_best = rest
                worst = (net.budget_ticks(name) + rest, (name, h.outcome, 0), nxt, why)
        on_path.discard(node)
        best[node] = worst
        return worst[0]

    total = longest((start, 0))
    steps: list[tuple[str, str, int]] = []
    node: tuple[str, int] | None = (start, 0)
    elapsed = 0
    seen: set[tuple[str, int]] = set()
    while node is not None and node not in seen and best[node][1] is not None:
        seen.add(node)
        _, (name, outcome, _), nxt, _ = best[node]  # type: ignore[misc]
        elapsed += net.budget_ticks(name)
        steps.append((name, outcome, elapsed))
        node = nxt
    return WorstPath(ticks=total, steps=tuple(steps), why=best[(start, 0)][3] if math.isinf(total) else "")


def in_time(net: IntentionNetwork, ticks: float) -> bool:
    """Whether a reaction of ``ticks`` meets the deadline under the network's reading."""
    return ticks < net.deadline_ticks if net.strict else ticks <= net.deadline_ticks


def is_safe(net: IntentionNetwork) -> bool:
    """``A[] not Perceptor.Error``, decided exactly."""
    return in_time(net, worst_path(net).ticks)


def _at(net: IntentionNetwork, ticks: int) -> IntentionNetwork:
    return net.with_planning(net.seconds(ticks))


def max_safe_planning_exact(net: IntentionNetwork) -> float:
    """The largest safe Planning budget in seconds (``inf`` if Planning cannot make a reaction late).

    Safety is monotone in the budget (a longer Planning never ends a path
    earlier), so a bisection over ticks finds the boundary. TimingError if not
    even 0 is safe.
    """
    top = net.deadline_ticks + 1  # Planning this long misses on any path it is on
    if is_safe(_at(net, top)):
        return math.inf
    if not is_safe(_at(net, 0)):
        raise TimingError(f"no Planning budget is safe, not even 0 s ({_at(net, 0).describe()}):\n"
                          f"{render_path(_at(net, 0))}")
    lo, hi = 0, top  # safe at lo, unsafe at hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if is_safe(_at(net, mid)) else (lo, mid)
    return net.seconds(lo)


def render_path(net: IntentionNetwork) -> str:
    """The worst reaction as lines a person reads, ending where the deadline goes."""
    path = worst_path(net)
    lines = [f"  {net.seconds(end):>8g} s  {net.intention(name).label} ends: {outcome}" for name, outcome, end in path.steps]
    if math.isinf(path.ticks):
        lines.append(f"  unbounded: {path.why}")
    else:
        rule = "<" if net.strict else "<="
        lines.append(f"  reaction completes at {net.seconds(int(path.ticks)):g} s; in time needs {rule} "
                     f"{net.seconds(net.deadline_ticks):g} s (the deadline)")
    return "\n".join(lines)


def require_safe_exact(net: IntentionNetwork) -> WorstPath:
    """The worst path of ``net`` if it is safe; else a TimingError naming the largest safe Planning budget."""
    path = worst_path(net)
    if in_time(net, path.ticks):
        return path
    planning = net.intention("Planning")
    try:
        advice = f"the largest safe Planning budget for these figures is {max_safe_planning_exact(net):g} s"
    except TimingError:
        advice = "no Planning budget is safe with these figures: lengthen the deadline or shorten the others"
    raise TimingError(f"refusing to start: Planning budget {planning.budget_s:g} s can miss the reaction deadline "
                      f"({net.describe()}); {advice}. Worst reaction:\n{render_path(net)}")
