"""The exact timing analysis (pure Python, what the daemon boots with) agrees with SPIN.

First the paper's table by hand, then many seeded random networks (random budgets,
deadlines, ticks, replan allowances, readings and routing tables): on each, the
exact verdict equals SPIN's, and the exact largest safe Planning budget is safe
for SPIN while one tick more is not. ``TIMING_NETWORKS`` sets how many.
"""

from __future__ import annotations

import math
import os
import random

import pytest

from agentd.timing import (COMPLETED, Guard, Handoff, IntentionNetwork, TimingError, check, default_network, is_safe,
                           max_safe_planning_exact, require_safe_exact, worst_path)
from agentd.timing.network import DEFAULT_INTENTIONS

NETWORKS = int(os.environ.get("TIMING_NETWORKS", "20"))
CHANNELS = ("safe_path", "planning", "broker", COMPLETED)


@pytest.mark.parametrize("kwargs, expected", [
    ({}, 2.0),  # the paper's result: 4 + 2P < 10
    ({"strict": False}, 3.0),
    ({"tick_s": 0.5}, 2.5),
    ({"tick_s": 0.01}, 2.99),
    ({"deadline": 20.0}, 7.0),
    ({"max_replans": 0}, 6.0),  # 1 + 1 + P + 1 < 10 without the Broker's replan
])
def test_the_papers_table(kwargs, expected):
    assert max_safe_planning_exact(default_network(**kwargs)) == pytest.approx(expected)


def test_the_worst_path_is_the_papers_and_an_unsafe_budget_is_refused_with_it():
    path = worst_path(default_network(planning=2.0))
    assert path.ticks == 8
    assert [(n, o) for n, o, _ in path.steps] == [("Reactive", "critical"), ("SafePath", "none_safe"),
                                                  ("Planning", "done"), ("Broker", "invalid"), ("Planning", "done"),
                                                  ("Broker", "valid")]
    with pytest.raises(TimingError) as e:
        require_safe_exact(default_network(planning=3.0))
    text = str(e.value)
    assert "refusing to start" in text and "largest safe Planning budget for these figures is 2 s" in text
    assert "reaction completes at 10 s; in time needs < 10 s" in text


def test_without_urgency_nothing_is_safe_and_loops_are_unbounded():
    with pytest.raises(TimingError, match="not even 0"):
        max_safe_planning_exact(default_network(urgent=False))
    looping = IntentionNetwork(deadline_s=10.0, handoffs=(
        Handoff(source="Reactive", outcome="go", channel="planning"),
        Handoff(source="SafePath", outcome="found", channel=COMPLETED),
        Handoff(source="Planning", outcome="done", channel="broker"),
        Handoff(source="Broker", outcome="again", channel="planning"),  # no replan guard: forever
        Handoff(source="Broker", outcome="valid", channel=COMPLETED)))
    path = worst_path(looping)
    assert math.isinf(path.ticks) and "loop" in path.why and not is_safe(looping)


def random_network(rng: random.Random) -> IntentionNetwork:
    """A valid network, mostly with a finite worst case, whose cycles all take time.

    Unguarded handoffs go forward (Reactive, Safe-Path, Planning, Broker, done);
    backward ones take a replan (none to itself: a process cannot rendezvous with itself), so most tables are bounded; now and then an
    extra unguarded or exhausted-replan row makes one unbounded or stuck.
    """
    tick = rng.choice([1.0, 1.0, 0.5])
    budgets = {i.name: rng.randint(1, 3) * tick for i in DEFAULT_INTENTIONS}
    intentions = tuple(i.__class__(name=i.name, trigger=i.trigger, budget_s=budgets[i.name], parameter=i.parameter,
                                   label=i.label) for i in DEFAULT_INTENTIONS)
    order = [i.trigger for i in DEFAULT_INTENTIONS][1:] + [COMPLETED]  # channels after Reactive's stimulus
    handoffs = []
    for n, i in enumerate(DEFAULT_INTENTIONS):
        forward = order[n:]  # the channels of the intentions after this one, and completion
        for k in range(rng.randint(1, 3)):
            backs = order[: max(n - 1, 0)]  # earlier intentions' triggers (never its own: no self-rendezvous)
            if k == 0 or not backs or rng.random() < 0.6:
                handoffs.append(Handoff(source=i.name, outcome=f"o{k}", channel=rng.choice(forward)))
            else:  # back to an earlier intention, at the price of a replan
                handoffs += [Handoff(source=i.name, outcome=f"o{k}", channel=rng.choice(backs), guard=Guard.REPLAN_LEFT),
                             Handoff(source=i.name, outcome=f"o{k}", channel=rng.choice(forward),
                                     guard=Guard.NO_REPLAN_LEFT)]
    if rng.random() < 0.15:  # an unbounded loop, or an intention stuck once the replans are used up
        src = rng.choice(DEFAULT_INTENTIONS[2:]).name
        guard = rng.choice([Guard.ALWAYS, Guard.REPLAN_LEFT])
        handoffs.append(Handoff(source=src, outcome="odd", channel="safe_path",
                                guard=guard))
    return IntentionNetwork(deadline_s=rng.randint(4, 20) * tick, tick_s=tick, intentions=intentions,
                            handoffs=tuple(handoffs), max_replans=rng.randint(0, 2),
                            strict=rng.random() < 0.7, urgent=rng.random() < 0.92)


@pytest.mark.parametrize("seed", range(NETWORKS))
def test_exact_analysis_agrees_with_spin_on_generated_networks(seed):
    rng = random.Random(seed)
    net = random_network(rng)
    at = net.with_planning(rng.randint(0, 6) * net.tick_s)
    assert is_safe(at) == check(at).safe, at.handoffs
    try:
        best = max_safe_planning_exact(net)
    except TimingError:
        assert not check(net.with_planning(0.0)).safe, net.handoffs  # SPIN: not even 0 is safe
        return
    if math.isinf(best):  # Planning cannot make a reaction late: safe even past the deadline
        assert check(net.with_planning(net.seconds(net.deadline_ticks + 1))).safe, net.handoffs
        return
    assert check(net.with_planning(best)).safe, (best, net.handoffs)
    assert not check(net.with_planning(best + net.tick_s)).safe, (best, net.handoffs)


def test_a_handoff_to_its_own_trigger_is_refused():
    with pytest.raises(ValueError, match="its own trigger"):
        IntentionNetwork(deadline_s=10.0, handoffs=(
            Handoff(source="Reactive", outcome="go", channel="planning"),
            Handoff(source="SafePath", outcome="found", channel=COMPLETED),
            Handoff(source="Planning", outcome="again", channel="planning", guard=Guard.REPLAN_LEFT),
            Handoff(source="Planning", outcome="done", channel="broker"),
            Handoff(source="Broker", outcome="valid", channel=COMPLETED)))
