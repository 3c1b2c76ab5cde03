"""Run-time check of the model's assumptions: measured durations against declared budgets.

The verification is only as good as its inputs: it assumes every intention ends
within its budget. The daemon reports each measured intention duration and each
stimulus-to-reaction time here; they are kept as histograms for the ``status``
queryable, and a duration above its budget is logged as
``timing.assumption_violated`` (a reaction past the deadline as
``timing.deadline_missed``). Pure bookkeeping: the caller measures, with its clock.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

from agentd.timing.network import IntentionNetwork

# Bucket upper bounds as fractions of the budget (or of the deadline for reactions);
# the last bucket catches everything above twice the budget.
FRACTIONS: tuple[float, ...] = (0.25, 0.5, 0.75, 0.9, 1.0, 1.25, 1.5, 2.0)

log = logging.getLogger("agentd.timing")


@dataclass(kw_only=True)
class Histogram:
    """Counts of measured seconds per bucket, plus count, sum and max."""

    limit_s: float  # the budget or the deadline the buckets are scaled to
    bounds_s: tuple[float, ...]
    counts: list[int] = field(default_factory=list)
    count: int = 0
    sum_s: float = 0.0
    max_s: float = 0.0
    over: int = 0  # measurements beyond the limit (violations or misses)

    @classmethod
    def scaled(cls, limit_s: float) -> Histogram:
        bounds = tuple(round(f * limit_s, 9) for f in FRACTIONS)
        return cls(limit_s=limit_s, bounds_s=bounds, counts=[0] * (len(bounds) + 1))

    def add(self, seconds: float) -> None:
        index = next((k for k, bound in enumerate(self.bounds_s) if seconds <= bound), len(self.bounds_s))
        self.counts[index] += 1
        self.count += 1
        self.sum_s += seconds
        self.max_s = max(self.max_s, seconds)

    def snapshot(self) -> dict[str, Any]:
        """Plain data (msgpack/JSON-safe): non-cumulative bucket counts with upper bounds."""
        buckets = [{"le": bound, "count": n} for bound, n in zip(self.bounds_s, self.counts)]
        buckets.append({"le": "+Inf", "count": self.counts[-1]})
        return {"limit_s": self.limit_s, "count": self.count, "sum_s": round(self.sum_s, 9),
                "mean_s": round(self.sum_s / self.count, 9) if self.count else None,
                "max_s": self.max_s if self.count else None, "over": self.over, "buckets": buckets}


def _measured(what: str, seconds: float) -> float:
    if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not math.isfinite(seconds) or seconds < 0:
        raise ValueError(f"measured {what} must be a finite number of seconds >= 0, got {seconds!r}")
    return float(seconds)


class TimingMonitor:
    """Histograms of intention durations and reaction times, and counts of broken assumptions."""

    def __init__(self, network: IntentionNetwork, *, logger: logging.Logger | None = None) -> None:
        self.network = network
        self.log = logger or log
        self.intentions = {i.name: Histogram.scaled(i.budget_s) for i in network.intentions}
        self.reactions = Histogram.scaled(network.deadline_s)

    def record(self, intention: str, seconds: float) -> bool:
        """Add one measured run of ``intention``; False (and a warning) if it overran its budget."""
        name = self.network.intention(intention).name
        seconds = _measured(f"{name} duration", seconds)
        hist = self.intentions[name]
        hist.add(seconds)
        if seconds <= hist.limit_s:
            return True
        hist.over += 1
        self.log.warning("timing.assumption_violated intention=%s measured_s=%.6f budget_s=%.6f",
                         name, seconds, hist.limit_s,
                         extra={"event": "timing.assumption_violated", "intention": name,
                                "measured_s": seconds, "budget_s": hist.limit_s})
        return False

    def record_reaction(self, seconds: float) -> bool:
        """Add one stimulus-to-reaction time; False (and a warning) if it missed the deadline."""
        seconds = _measured("reaction time", seconds)
        self.reactions.add(seconds)
        deadline = self.network.deadline_s
        if seconds < deadline or (seconds == deadline and not self.network.strict):
            return True
        self.reactions.over += 1
        self.log.warning("timing.deadline_missed reaction_s=%.6f deadline_s=%.6f strict=%s",
                         seconds, deadline, self.network.strict,
                         extra={"event": "timing.deadline_missed", "reaction_s": seconds,
                                "deadline_s": deadline, "strict": self.network.strict})
        return False

    @property
    def violations(self) -> int:
        return sum(h.over for h in self.intentions.values())

    @property
    def misses(self) -> int:
        return self.reactions.over

    def snapshot(self) -> dict[str, Any]:
        """Everything for the ``status`` queryable, as plain data."""
        return {
            "network": self.network.describe(),
            "intentions": {name: h.snapshot() for name, h in self.intentions.items()},
            "reactions": self.reactions.snapshot(),
            "violations": self.violations,
            "deadline_misses": self.misses,
        }
