"""Broker: enables the itinerary that best satisfies the active goal; asks for one replan if none is valid."""

from __future__ import annotations

from agentd.daemon.perceptions import EventKind
from agentd.daemon.scheduler import Reaction
from agentd.daemon.view import IntentionView
from agentd.planning.broker import choose


class Broker:
    name = "Broker"

    def __init__(self, agent: IntentionView) -> None:
        self.agent = agent

    async def run(self, reaction: Reaction, deadline: float) -> str:
        a = self.agent
        if not a.can_plan():
            return "valid"
        outcome = reaction.data.get("outcome")
        if reaction.event.kind is EventKind.EPOCH and outcome is not None:
            it = outcome.itinerary
            if a.valid(it):
                await a.enable(it)
                return "valid"
            reaction.data.pop("outcome", None)  # replan locally (at most once, by the table)
            await a.enable(a.keep_commitment_only())
            return "invalid"
        assert a.beliefs.problem is not None  # can_plan() holds only with a mission
        picked = choose(a.library.items, a.beliefs.goal, a.valid, a.beliefs.problem.rank)
        if picked is None:
            return "invalid"
        a.adopt_tail(picked)
        return "valid"

    def cut(self, reaction: Reaction) -> str:
        return "invalid"
