"""Section 5.3 metrics, recomputed from an observation log (pure; see docs/MODEL.md).

An observation log is a sequence of ``(t, target)`` pairs: target index ``target``
had an observation *completed* at step ``t``. Every target counts as observed at
step 0 (the mission starts with a fresh picture), and the run is cut at the
horizon ``H``: the open gap of each target at ``H`` counts as idleness (it is
real ignorance), so ``idle_worst`` and ``ECI_worst`` are never optimistic.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Sequence

import numpy as np

from agentd.model.eci import EventModel


@dataclass(frozen=True, kw_only=True)
class RunMetrics:
    horizon: int
    t_exp: float  # steps until every target was observed once; inf if some never was
    idle_worst: int  # longest gap (steps) any target went unobserved
    eci_mean: float  # time average over steps 1..H of the fleet's instantaneous ECI
    eci_worst: float  # largest ECI accrued by one target over one gap
    utility_mean: float  # mean over targets of the time-averaged target utility (eq. 9)
    utility_worst: float  # smallest time-averaged target utility
    observations: int

    def as_dict(self) -> dict[str, float]:
        return {k: (None if isinstance(v, float) and math.isinf(v) else v) for k, v in asdict(self).items()}


def observation_times(log: Iterable[tuple[int, int]], n_targets: int, horizon: int) -> list[list[int]]:
    """Per target, the sorted steps of its completed observations within ``[1, horizon]``."""
    times: list[list[int]] = [[] for _ in range(n_targets)]
    for t, k in log:
        if 0 < t <= horizon:
            times[k].append(int(t))
    for ts in times:
        ts.sort()
    return times


def last_observed(times: Sequence[int], horizon: int) -> np.ndarray:
    """L(t) for t = 0..horizon: the step of the last observation completed at or before t."""
    marks = np.zeros(horizon + 1, dtype=np.int64)
    for t in times:
        marks[t] = t
    return np.maximum.accumulate(marks)


def instantaneous_eci(models: Sequence[EventModel], log: Iterable[tuple[int, int]], horizon: int) -> np.ndarray:
    """The fleet's ECI at every step 0..horizon: sum over targets of ECI since their last observation."""
    times = observation_times(log, len(models), horizon)
    total = np.zeros(horizon + 1)
    steps = np.arange(horizon + 1)
    for m, ts in zip(models, times):
        total += _target_eci(m, last_observed(ts, horizon), steps)
    return total


def _target_eci(m: EventModel, last: np.ndarray, steps: np.ndarray) -> np.ndarray:
    n = (steps - last).astype(float)
    if m.stationary:
        return m.p[0] * m.c * (n * (n + 1) / 2.0 if m.linear else n)
    return np.array([m.gap_eci(int(a), int(t)) for a, t in zip(last, steps)])


def run_metrics(models: Sequence[EventModel], beta: float, log: Sequence[tuple[int, int]], horizon: int) -> RunMetrics:
    """All section 5.3 metrics of one run."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 step, got {horizon}")
    times = observation_times(log, len(models), horizon)
    steps = np.arange(horizon + 1)
    firsts = [ts[0] if ts else math.inf for ts in times]
    idle_worst = 0
    eci_worst = 0.0
    total = np.zeros(horizon + 1)
    utilities = []
    for m, ts in zip(models, times):
        bounds = [0, *ts, horizon]
        for a, b in zip(bounds, bounds[1:]):
            idle_worst = max(idle_worst, b - a)
            eci_worst = max(eci_worst, m.gap_eci(a, b))
        eci = _target_eci(m, last_observed(ts, horizon), steps)
        total += eci
        utilities.append(float(np.mean(np.power(beta, eci[1:]))))
    return RunMetrics(
        horizon=horizon,
        t_exp=float(max(firsts)),
        idle_worst=int(idle_worst),
        eci_mean=float(np.mean(total[1:])),
        eci_worst=float(eci_worst),
        utility_mean=float(np.mean(utilities)),
        utility_worst=float(np.min(utilities)),
        observations=sum(len(ts) for ts in times),
    )


def efficiency(eci_central: np.ndarray, eci_negotiated: np.ndarray) -> np.ndarray:
    """E_neg(t) of eq. 13 at every step where the negotiated ECI is positive."""
    if eci_central.shape != eci_negotiated.shape:
        raise ValueError("both ECI series must cover the same steps")
    mask = eci_negotiated > 0
    return eci_central[mask] / eci_negotiated[mask]
