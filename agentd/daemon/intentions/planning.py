"""Planning: fills the itinerary library; at a decision epoch, inside the DSA negotiation."""

from __future__ import annotations

from agentd.daemon.library import run_planner
from agentd.daemon.perceptions import EventKind
from agentd.daemon.scheduler import Reaction
from agentd.daemon.view import IntentionView
from agentd.planning.conflicts import check_strategic_collisions
from agentd.planning.micro import PlanRequest


class Planning:
    """At an epoch: negotiate (N_neg rounds + commit round). Otherwise: replan locally around the peers' last proposals.

    A local replan can only change the uncommitted part of the itinerary: it
    becomes this vehicle's starting proposal at the next epoch. When the budget
    runs out the scheduler cuts it; whatever candidates were found stay in the
    library, and an interrupted negotiation takes no new commitment.
    """

    name = "Planning"

    def __init__(self, agent: IntentionView) -> None:
        self.agent = agent

    async def run(self, reaction: Reaction, deadline: float) -> str:
        a = self.agent
        if not a.can_plan():
            if reaction.event.kind is EventKind.EPOCH:
                await a.abstain()  # answer the rounds with an empty proposal: peers need not wait for us
            return "done"
        if reaction.event.kind is EventKind.EPOCH and "outcome" not in reaction.data:
            reaction.data["outcome"] = await a.negotiate(reaction, deadline)
            return "done"
        problem = a.beliefs.problem
        assert problem is not None
        mine = a.beliefs.itinerary or a.empty_itinerary()
        peers = [p.itinerary for p in a.peer_proposals()]
        _, free, _ = check_strategic_collisions(mine, peers, range(problem.n))
        request = PlanRequest(now=a.now_step(), situation=a.situation(), candidates=free,
                              last_obs=tuple(a.beliefs.last_obs), max_expansions=a.config.max_expansions)
        run = await run_planner(problem, request, deadline - a.config.margin_s, slowdown_s=a.config.planner_slowdown_s)
        a.count("planner_calls")
        a.count("planner_cuts", int(run.cut))
        if run.candidates:
            a.library.fill(run.candidates)
        return "done"

    def cut(self, reaction: Reaction) -> str:
        self.agent.count("cut_negotiations", int(reaction.event.kind is EventKind.EPOCH))
        return "done"
