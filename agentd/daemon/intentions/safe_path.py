"""Safe-Path: after a new threat or no-fly zone, find a safe itinerary among the last ones found."""

from __future__ import annotations

from agentd.daemon.scheduler import Reaction
from agentd.daemon.view import IntentionView


class SafePath:
    """Keeps the committed target on a re-routed safe path if there is one; prunes the library."""

    name = "SafePath"

    def __init__(self, agent: IntentionView) -> None:
        self.agent = agent

    async def run(self, reaction: Reaction, deadline: float) -> str:
        a = self.agent
        a.library.keep(a.valid)
        if await a.reroute_committed():
            return "found"
        safe = [it for it in a.library.items if it.visits]
        if safe:
            a.adopt_tail(safe[-1])
        a.release_commitment()
        return "none_safe"

    def cut(self, reaction: Reaction) -> str:
        self.agent.release_commitment()
        return "none_safe"
