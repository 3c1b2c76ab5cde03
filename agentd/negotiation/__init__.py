"""agentd/negotiation: the negotiation seam (``base``) and its two negotiators, chosen by the mission."""

from __future__ import annotations

import random

from agentd.model.mission import NegotiationKind
from agentd.model.problem import Problem
from agentd.negotiation.base import Action, Done, Negotiator, Outcome, Plan, Proposal, Send
from agentd.negotiation.dsa import DsaNegotiator
from agentd.negotiation.patrol import PatrolNegotiator, build as patrol_build

__all__ = ["Action", "Done", "DsaNegotiator", "Negotiator", "Outcome", "PatrolNegotiator", "Plan", "Proposal",
           "Send", "make_negotiator"]


def make_negotiator(kind: NegotiationKind | str, problem: Problem, vehicle: int, *, rng: random.Random,
                    max_expansions: int = 48, align: int = 1, margin: int = 0, lag: int = 0,
                    defer_plans: bool = False) -> Negotiator:
    """The mission's negotiator for ``vehicle`` (``defer_plans``: the driver builds patrol plans off-line).

    ``align``, ``margin`` and ``lag`` are the patrol's: plans rebuilt on
    multiples of ``align`` epochs, ``margin`` steps allowed per visit for real
    flight, observations younger than ``lag`` steps left out of plans (they may
    still be in flight to a peer).
    """
    kind = NegotiationKind(kind)
    if kind is NegotiationKind.DSA:
        return DsaNegotiator(problem, vehicle, rng=rng, max_expansions=max_expansions)
    return PatrolNegotiator(problem, vehicle, align=align, margin=margin, lag=lag,
                            builder=None if defer_plans else patrol_build)

