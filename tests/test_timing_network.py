"""The single description of the intention network: validation, ticks, routing, generated model."""

from __future__ import annotations

import math

import pytest

from agentd.timing import COMPLETED, PERCEPTOR, Guard, Handoff, Intention, IntentionNetwork, TimingError, default_network
from agentd.timing.network import DEFAULT_HANDOFFS, DEFAULT_INTENTIONS
from agentd.timing.promela import generate


def test_default_network_is_the_papers() -> None:
    net = default_network()
    assert net.names == ("Reactive", "SafePath", "Planning", "Broker")
    assert net.deadline_s == 10 and net.max_replans == 1 and net.strict and net.urgent
    assert [net.budget_s(n) for n in net.names] == [1, 1, 2, 1]
    assert net.intention("Safe-Path").label == "Safe-Path"
    assert net.intention("safe_path") is net.intention("SafePath")


def test_seconds_map_to_ticks_conservatively() -> None:
    net = default_network(planning=0.5, tick_s=0.05, deadline=10.0)
    assert net.budget_ticks("Planning") == 10  # 0.5 / 0.05 is 10.000000000000002 in floats
    assert net.deadline_ticks == 200
    odd = default_network(planning=0.51, deadline=9.99, tick_s=0.05)
    assert odd.budget_ticks("Planning") == 11  # budgets round up
    assert odd.deadline_ticks == 199  # the deadline rounds down
    assert net.seconds(3) == 0.15


@pytest.mark.parametrize("kwargs", [
    dict(planning=-1.0), dict(planning=math.nan), dict(br_time=math.inf), dict(deadline=0.0),
    dict(tick_s=0.0), dict(deadline=0.5, tick_s=1.0), dict(tick_s=0.0001), dict(max_replans=-1),
])
def test_bad_figures_are_rejected(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        default_network(**kwargs)


def test_the_table_must_be_closed() -> None:
    with pytest.raises(ValueError, match="unknown channel"):
        IntentionNetwork(deadline_s=10, handoffs=DEFAULT_HANDOFFS + (
            Handoff(source="Planning", outcome="lost", channel="nowhere"),))
    with pytest.raises(ValueError, match="no outcome"):
        IntentionNetwork(deadline_s=10, handoffs=tuple(h for h in DEFAULT_HANDOFFS if h.source != "Broker"))
    with pytest.raises(ValueError, match="only the Perceptor"):
        IntentionNetwork(deadline_s=10, handoffs=DEFAULT_HANDOFFS + (
            Handoff(source="Broker", outcome="again", channel="stimulus"),))
    with pytest.raises(ValueError, match="identifier"):
        Intention(name="Safe-Path", trigger="safe_path", budget_s=1.0, parameter="SP_time")


def test_route_is_the_schedulers_table() -> None:
    net = default_network()
    assert net.route("Reactive", "critical", replans_used=0).channel == "safe_path"
    assert net.target(net.route("SafePath", "none_safe", replans_used=0).channel) == "Planning"
    first = net.route("Broker", "invalid", replans_used=0)
    assert first.channel == "planning" and first.guard is Guard.REPLAN_LEFT
    second = net.route("Broker", "invalid", replans_used=1)  # at most one replan
    assert second.channel == COMPLETED and net.target(second.channel) == PERCEPTOR
    with pytest.raises(TimingError, match="no handoff for outcome 'bogus'"):
        net.route("Broker", "bogus", replans_used=0)
    with pytest.raises(TimingError, match="no intention"):
        net.route("Pilot", "done", replans_used=0)


def test_with_budget_changes_one_intention_only() -> None:
    net = default_network()
    other = net.with_planning(4.0)
    assert other.budget_s("Planning") == 4.0 and net.budget_s("Planning") == 2.0
    assert [other.budget_s(n) for n in ("Reactive", "SafePath", "Broker")] == [1, 1, 1]


def test_promela_is_generated_from_the_description() -> None:
    net = default_network(planning=4, strict=True)
    text = generate(net)
    assert text == generate(default_network(planning=4))  # deterministic: the cache key
    assert "#define T_Planning 4" in text and "#define DEADLINE 10" in text
    assert "#define IN_TIME (elapsed < DEADLINE)" in text
    assert "timeout && reacting" in text  # urgent: time passes only when nothing can move
    for intention in DEFAULT_INTENTIONS:
        assert f"active proctype {intention.name}()" in text
    for h in DEFAULT_HANDOFFS:
        assert f"{h.source} {h.outcome} {h.channel}" in text
    loose = generate(default_network(planning=4, strict=False, urgent=False))
    assert "#define IN_TIME (elapsed <= DEADLINE)" in loose and "timeout" not in loose
