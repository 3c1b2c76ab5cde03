"""Reactive: reacts to a revised belief by choosing which intention handles the event."""

from __future__ import annotations

from agentd.daemon.perceptions import EventKind
from agentd.daemon.scheduler import Reaction
from agentd.daemon.view import IntentionView


class Reactive:
    """Section 3.4: a new threat/NFZ the itinerary violates goes to Safe-Path, low fuel home, the rest to Planning."""

    name = "Reactive"

    def __init__(self, agent: IntentionView) -> None:
        self.agent = agent

    async def run(self, reaction: Reaction, deadline: float) -> str:
        ev = reaction.event
        b = self.agent.beliefs
        if ev.kind in (EventKind.THREAT, EventKind.NO_FLY_ZONE):
            return "critical" if self.agent.itinerary_violated() else "replan"
        if ev.kind is EventKind.FUEL_LEVEL and b.low_fuel:
            await self.agent.go_home("low fuel")
            return "go_home"
        if ev.kind is EventKind.COMMAND and b.recalled:
            await self.agent.go_home("recalled by the GCS")
            return "go_home"
        if ev.kind is EventKind.COMMAND and b.holding:
            await self.agent.hold()
        return "replan"

    def cut(self, reaction: Reaction) -> str:
        return "replan"
