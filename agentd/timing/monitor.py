"""Run-time check of the model's assumptions: measured durations against declared budgets.

The verification is only as good as its inputs: it assumes every intention ends
within its budget *when it has a CPU*. The daemon reports each measured
intention duration (wall time) here, with the time its thread waited on the
host's run queue during the run (``agentd.timing.schedstat``), and each
stimulus-to-reaction time; they are kept as histograms for the ``status``
queryable. A run above its budget is one of two things:

* ``timing.host_preempted``: within the budget once the run-queue wait is taken
  off. The intention did what the model assumes; the host did not run it (on
  the rig, 16 companions on 2 cores). Counted, its wait kept in a histogram,
  logged (rate-limited) — shown, never hidden, but not a broken assumption.
* ``timing.assumption_violated``: over the budget even without the wait (or
  with no wait known). The verified model no longer holds.

A reaction past the deadline is ``timing.deadline_missed`` whatever the cause:
a missed deadline is missed. Pure bookkeeping: the caller measures, with its
clocks; only the log's rate limit reads one (injectable).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from agentd.ratelimit import RateLimiter
from agentd.timing.network import IntentionNetwork

# Bucket upper bounds as fractions of the budget (or of the deadline for reactions);
# the last bucket catches everything above twice the budget.
FRACTIONS: tuple[float, ...] = (0.25, 0.5, 0.75, 0.9, 1.0, 1.25, 1.5, 2.0)

log = logging.getLogger("agentd.timing")

#: at most one ``timing.host_preempted`` warning per intention per this many seconds (the rest are counted)
PREEMPTED_LOG_INTERVAL_S = 10.0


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


def _maybe(seconds: float | None) -> str:
    return "unknown" if seconds is None else f"{seconds:.6f}"


@dataclass
class IntentionTiming:
    """One intention's runs: wall durations against the budget, run-queue waits, CPU time, and the verdicts."""

    wall: Histogram
    wait: Histogram  # run-queue wait of every run whose wait is known
    cpu: Histogram  # time on a CPU of every run whose CPU time was given
    host_preempted: int = 0
    wait_unknown: int = 0  # runs measured without a run-queue wait (no schedstat): judged on wall time alone

    @classmethod
    def scaled(cls, budget_s: float) -> IntentionTiming:
        return cls(wall=Histogram.scaled(budget_s), wait=Histogram.scaled(budget_s), cpu=Histogram.scaled(budget_s))

    def snapshot(self) -> dict[str, Any]:
        return {**self.wall.snapshot(), "host_preempted": self.host_preempted, "wait_unknown": self.wait_unknown,
                "wait": self.wait.snapshot(), "cpu": self.cpu.snapshot()}


class TimingMonitor:
    """Histograms of intention durations and reaction times, and counts of broken assumptions and pre-emptions."""

    def __init__(self, network: IntentionNetwork, *, logger: logging.Logger | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 preempted_log_interval_s: float = PREEMPTED_LOG_INTERVAL_S) -> None:
        self.network = network
        self.log = logger or log
        self._preempted_log = RateLimiter(preempted_log_interval_s, clock)  # per intention; every run is counted
        self.runs = {i.name: IntentionTiming.scaled(i.budget_s) for i in network.intentions}
        self.intentions = {name: t.wall for name, t in self.runs.items()}  # wall-time histograms, as before
        self.reactions = Histogram.scaled(network.deadline_s)

    def record(self, intention: str, seconds: float, *, waited_s: float | None = None,
               cpu_s: float | None = None) -> bool:
        """Add one measured run of ``intention``: wall ``seconds``, of which ``waited_s`` on the host's run queue.

        True if the assumption held: within the budget, or over it only by the
        run-queue wait (counted and logged as ``timing.host_preempted``). False
        (and a ``timing.assumption_violated`` warning) if it overran even
        without the wait. ``waited_s=None``: not known, judged on wall time.
        """
        name = self.network.intention(intention).name
        seconds = _measured(f"{name} duration", seconds)
        waited = None if waited_s is None else min(_measured(f"{name} run-queue wait", waited_s), seconds)
        cpu = None if cpu_s is None else _measured(f"{name} CPU time", cpu_s)
        run = self.runs[name]
        run.wall.add(seconds)
        if waited is None:
            run.wait_unknown += 1
        else:
            run.wait.add(waited)
        if cpu is not None:
            run.cpu.add(cpu)
        budget = run.wall.limit_s
        if seconds <= budget:
            return True
        if waited is not None and seconds - waited <= budget:
            run.host_preempted += 1
            self._log_preempted(run, name, seconds, waited, budget, cpu)
            return True
        run.wall.over += 1
        self.log.warning("timing.assumption_violated intention=%s measured_s=%.6f budget_s=%.6f waited_s=%s cpu_s=%s",
                         name, seconds, budget, _maybe(waited), _maybe(cpu),
                         extra={"event": "timing.assumption_violated", "intention": name,
                                "measured_s": seconds, "waited_s": waited, "budget_s": budget, "cpu_s": cpu})
        return False

    def _log_preempted(self, run: IntentionTiming, name: str, seconds: float, waited: float, budget: float,
                       cpu: float | None) -> None:
        suppressed = self._preempted_log.allow(name)
        if suppressed is None:
            return
        self.log.warning("timing.host_preempted intention=%s measured_s=%.6f waited_s=%.6f budget_s=%.6f "
                         "cpu_s=%s total=%d not_logged_since_last=%d",
                         name, seconds, waited, budget, _maybe(cpu), run.host_preempted, suppressed,
                         extra={"event": "timing.host_preempted", "intention": name, "measured_s": seconds,
                                "waited_s": waited, "budget_s": budget, "cpu_s": cpu, "total": run.host_preempted,
                                "suppressed": suppressed})

    def record_reaction(self, seconds: float) -> bool:
        """Add one stimulus-to-reaction time (wall clock, pre-emption included); False (and a warning) if late."""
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
    def host_preempted(self) -> int:
        return sum(t.host_preempted for t in self.runs.values())

    @property
    def misses(self) -> int:
        return self.reactions.over

    def snapshot(self) -> dict[str, Any]:
        """Everything for the ``status`` queryable, as plain data."""
        return {
            "network": self.network.describe(),
            "intentions": {name: t.snapshot() for name, t in self.runs.items()},
            "reactions": self.reactions.snapshot(),
            "violations": self.violations,
            "host_preempted": self.host_preempted,
            "deadline_misses": self.misses,
        }
