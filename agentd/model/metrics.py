"""Section 5.3 metrics, recomputed from an observation log (pure; see docs/MODEL.md).

An observation log is a sequence of ``(t, target)`` pairs: target index ``target``
had an observation *completed* at step ``t``. Every target counts as observed at
step 0 (the mission starts with a fresh picture), and the run is cut at the
horizon ``H``: the open gap of each target at ``H`` counts as idleness (it is
real ignorance), so ``idle_worst`` and ``ECI_worst`` are never optimistic.

Targets that come and go (the simulator's scheduled events) pass ``spans``:
target ``k`` exists from step ``a`` to step ``r`` (``r`` None: to the horizon).
It counts only while it exists: it is fresh at ``a`` (its first gap is
``[a, o_1]``), its last gap ends at ``r``, and the fleet's instantaneous ECI
leaves it out before ``a`` and from ``r`` on; ``t_exp`` is the longest wait for
a first observation, ``o_1 − a``, over the targets observed before removal.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Iterable, Optional, Sequence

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


Span = tuple[int, Optional[int]]  # (first step the target exists, removal step or None)


def _spans(spans: Sequence[Span] | None, n: int, horizon: int) -> list[tuple[int, int, bool]]:
    """Per target ``(start, end, removed)`` clipped to ``[0, horizon]``; everything lives all run by default."""
    if spans is None:
        return [(0, horizon, False)] * n
    if len(spans) != n:
        raise ValueError(f"spans must give one (start, end) per target: {len(spans)} for {n} targets")
    out = []
    for a, r in spans:
        end = horizon if r is None or r > horizon else r
        if not 0 <= a <= end:
            raise ValueError(f"a target's span ({a}, {r}) must satisfy 0 <= start <= end")
        out.append((a, end, r is not None and r <= horizon))
    return out


def last_observed(times: Sequence[int], horizon: int, start: int = 0) -> np.ndarray:
    """L(t) for t = 0..horizon: the step of the last observation completed at or before t (``start`` if none)."""
    marks = np.full(horizon + 1, start, dtype=np.int64)
    for t in times:
        marks[t] = t
    return np.maximum.accumulate(marks)


def instantaneous_eci(models: Sequence[EventModel], log: Iterable[tuple[int, int]], horizon: int,
                      spans: Sequence[Span] | None = None) -> np.ndarray:
    """The fleet's ECI at every step 0..horizon: sum over existing targets of ECI since their last observation."""
    times = observation_times(log, len(models), horizon)
    total = np.zeros(horizon + 1)
    steps = np.arange(horizon + 1)
    for m, ts, span in zip(models, times, _spans(spans, len(models), horizon)):
        total += _lifetime_eci(m, ts, span, steps)
    return total


def _lifetime_eci(m: EventModel, ts: Sequence[int], span: tuple[int, int, bool], steps: np.ndarray) -> np.ndarray:
    """One target's ECI at every step, zero outside ``[start, end]`` (``[start, end)`` once removed)."""
    a, end, removed = span
    eci = _target_eci(m, last_observed(ts, len(steps) - 1, a), steps)
    if a > 0 or removed:
        eci[(steps < a) | ((steps >= end) if removed else (steps > end))] = 0.0
    return eci


def _target_eci(m: EventModel, last: np.ndarray, steps: np.ndarray) -> np.ndarray:
    n = (steps - last).astype(float)
    if m.stationary:
        return m.p[0] * m.c * (n * (n + 1) / 2.0 if m.linear else n)
    if not m.linear:  # constant cost: c times the event probability summed over the gap, by prefix sums
        cum = np.concatenate(([0.0], np.cumsum([m.p_at(s) for s in range(int(steps[-1]))])))
        return m.c * (cum[steps] - cum[last])
    return np.array([m.gap_eci(int(a), int(t)) for a, t in zip(last, steps)])


def run_metrics(models: Sequence[EventModel], beta: float, log: Sequence[tuple[int, int]], horizon: int,
                spans: Sequence[Span] | None = None) -> RunMetrics:
    """All section 5.3 metrics of one run (targets counted only while they exist when ``spans`` is given)."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 step, got {horizon}")
    times = observation_times(log, len(models), horizon)
    steps = np.arange(horizon + 1)
    firsts = []
    idle_worst = 0
    eci_worst = 0.0
    total = np.zeros(horizon + 1)
    utilities = []
    for m, ts, span in zip(models, times, _spans(spans, len(models), horizon)):
        a, end, removed = span
        ts = [t for t in ts if a < t <= end]
        if ts or not removed:  # removed before its first observation: no wait to measure
            firsts.append(ts[0] - a if ts else math.inf)
        bounds = [a, *ts, end]
        for g0, g1 in zip(bounds, bounds[1:]):
            idle_worst = max(idle_worst, g1 - g0)
            eci_worst = max(eci_worst, m.gap_eci(g0, g1))
        eci = _lifetime_eci(m, ts, span, steps)
        total += eci
        alive = eci[max(1, a):end if removed else end + 1]
        utilities.append(float(np.mean(np.power(beta, alive))) if alive.size else 1.0)
    return RunMetrics(
        horizon=horizon,
        t_exp=float(max(firsts, default=0)),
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
