"""Closed-form sums over a piecewise-constant event probability (non-stationary ``p_e``).

Theory of operation. A target whose per-step event probability ``P(s)`` is
piecewise constant (``starts``, ``p``) has, between two steps, an ECI that is a
sum over at most a few *pieces* (maximal runs of steps with one rate), each of
which has a closed form: ``sum_{s=u}^{v-1} p = p (v - u)`` for the constant
cost and ``sum_{s=u}^{v-1} p (t - s) = p (v - u)(2t - u - v + 1) / 2`` (an
integer times ``p``) for the linear one. So ``eci(a, t)`` costs O(log segments
+ pieces spanned), summed from ``a`` forward so nothing cancels.

The window utility of eq. 11-12 sums ``beta ** ECI`` over the window:

* **constant cost**: ECI is additive, ``ECI(L, t) = ECI(L, o) + ECI(o, t)``, so
  ``gain = (1 - beta**ECI(L, o)) * sum_{t=o}^{W} beta**ECI(o, t)`` and on each
  piece the sum is geometric, ``e^{x0} (e^{m x} - 1) / (e^x - 1)`` evaluated
  with ``expm1``: O(pieces in the window), a product of positive terms (no
  cancellation, more accurate than the direct double sum);
* **linear cost**: ``beta ** (quadratic in t)`` has no closed sum. Where the
  whole range lies in one piece it is the stationary table of that piece's
  rate (``GapTable``, O(1)); across a rate change the suffix sums of the terms,
  one row per (start ``a``, window end ``W``), are built once and memoised, so
  the planner's many calls of one epoch share them (amortised O(1)).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import Callable, Iterator

_ROWS_LIMIT = 4096  # memoised suffix-sum rows before the memo is dropped (the window moves every epoch)


class RateProfile:
    """A piecewise-constant per-step probability with closed-form sums over its pieces."""

    def __init__(self, starts: tuple[int, ...], p: tuple[float, ...]) -> None:
        self.starts = starts
        self.p = p

    def piece_at(self, s: int) -> int:
        """Index of the piece holding step ``s`` (steps before the first start use the first piece)."""
        return max(0, bisect_right(self.starts, s) - 1)

    def pieces(self, a: int, b: int) -> Iterator[tuple[int, int, float]]:
        """``(u, v, p)`` for the runs of one rate covering steps ``a .. b-1``, in order."""
        starts, n = self.starts, len(self.starts)
        j = self.piece_at(a)
        u = a
        while u < b:
            v = b if j + 1 >= n else min(b, max(u, starts[j + 1]))
            if v > u:
                yield u, v, self.p[j]
            u = v
            j += 1

    def mass(self, a: int, b: int) -> float:
        """``sum_{s=a}^{b-1} P(s)``, 0 when ``b <= a``."""
        return sum(p * (v - u) for u, v, p in self.pieces(a, b))

    def delay_mass(self, a: int, t: int) -> float:
        """``sum_{s=a}^{t-1} P(s) (t - s)``: the linear cost's ECI before its factor ``c``."""
        return sum(p * ((v - u) * (2 * t - u - v + 1) // 2) for u, v, p in self.pieces(a, t))


def constant_cost_gain(profile: RateProfile, c: float, ln_beta: float, last: int, obs: int, end: int) -> float:
    """Eq. 11-12's window gain for a constant-cost target, ``last <= obs <= end``."""
    head = -math.expm1(ln_beta * c * profile.mass(last, obs))  # 1 - beta ** ECI(last, obs)
    if head == 0.0:
        return 0.0
    total, base = 0.0, 0.0  # base: P mass from obs to the start of the piece
    for u, v, p in profile.pieces(obs, end + 1):
        m, x = v - u, ln_beta * c * p
        series = float(m) if x == 0.0 else math.expm1(m * x) / math.expm1(x)  # sum_{i<m} e^{x i}
        total += math.exp(ln_beta * c * base) * series
        base += p * m
    return head * total


class SuffixRows:
    """Memoised ``sum_{t=lo}^{W} term(a, t)`` rows, one per (key, a, W), grown downward on demand."""

    def __init__(self, term: Callable[[int, int], float]) -> None:
        self.term = term
        self._rows: dict[tuple[int, int], list[float]] = {}

    def suffix(self, a: int, lo: int, end: int) -> float:
        """``sum_{t=lo}^{end} term(a, t)``; 0 for ``lo > end``."""
        if lo > end:
            return 0.0
        row = self._rows.get((a, end))
        if row is None:
            if len(self._rows) >= _ROWS_LIMIT:
                self._rows.clear()
            row = self._rows[(a, end)] = []
        need = end - lo + 1
        if len(row) < need:
            total = row[-1] if row else 0.0
            term = self.term
            for t in range(end - len(row), lo - 1, -1):  # row[i] = sum_{t=end-i}^{end}
                total += term(a, t)
                row.append(total)
        return row[need - 1]
