"""The batch fleet simulator: the planning core on a discrete clock, and the experiments flown with it.

``simulator`` flies a strategy (the negotiators, the centralized planner, or a
``baselines`` heuristic) over a mission; ``scenarios`` builds the missions,
``events`` (read by ``event_syntax``, placed by ``band``) and ``timeline``
change them during a run; ``experiment`` and ``experiment_cli`` are
``sitl experiment``, with ``summary``, ``plots`` and ``progress``.
"""

from sitl.batch.simulator import (
    CentralStrategy,
    DsaStrategy,
    LinkModel,
    NegotiationStats,
    NegotiatorStrategy,
    SimResult,
    Strategy,
    simulate,
)

__all__ = ["CentralStrategy", "DsaStrategy", "LinkModel", "NegotiationStats", "NegotiatorStrategy", "SimResult",
           "Strategy", "simulate"]
