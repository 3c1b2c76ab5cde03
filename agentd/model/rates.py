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
* **linear cost**: ``beta ** (quadratic in t)`` has no closed sum. Inside the
  piece of the gap's start ``a`` it is the stationary table of that piece's
  rate (``GapTable``, O(1)). In a later piece ``j`` starting at ``s``,
  ``ECI(a, t) = ECI(a, s) + c m D + c p_j m (m + 1) / 2`` with ``m = t - s``
  and ``D`` the P mass from ``a`` to ``s``: one row of prefix sums over ``m``
  per (piece, start), independent of the window, grown as the window moves
  and shared by every later epoch (amortised O(1) per call).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from typing import Iterator

_ROWS_LIMIT = 4096  # memoised rows per target before the memo is dropped (new starts keep coming)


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

    def same_piece(self, a: int, b: int) -> int | None:
        """The piece holding every step ``a .. b-1`` when there is one (the common, fast case)."""
        j = self.piece_at(a)
        return j if j + 1 >= len(self.starts) or b <= self.starts[j + 1] else None

    def mass(self, a: int, b: int) -> float:
        """``sum_{s=a}^{b-1} P(s)``, 0 when ``b <= a``."""
        if b <= a:
            return 0.0
        j = self.same_piece(a, b)
        if j is not None:
            return self.p[j] * (b - a)
        return sum(p * (v - u) for u, v, p in self.pieces(a, b))

    def delay_mass(self, a: int, t: int) -> float:
        """``sum_{s=a}^{t-1} P(s) (t - s)``: the linear cost's ECI before its factor ``c``."""
        return sum(p * ((v - u) * (2 * t - u - v + 1) // 2) for u, v, p in self.pieces(a, t))


def constant_cost_gain(profile: RateProfile, c: float, ln_beta: float, last: int, obs: int, end: int) -> float:
    """Eq. 11-12's window gain for a constant-cost target, ``last <= obs <= end``."""
    head = -math.expm1(ln_beta * c * profile.mass(last, obs))  # 1 - beta ** ECI(last, obs)
    if head == 0.0:
        return 0.0
    j = profile.same_piece(obs, end + 1)
    if j is not None:  # the whole window in one piece: one geometric sum
        m, x = end + 1 - obs, ln_beta * c * profile.p[j]
        return head * (float(m) if x == 0.0 else math.expm1(m * x) / math.expm1(x))
    total, base = 0.0, 0.0  # base: P mass from obs to the start of the piece
    for u, v, p in profile.pieces(obs, end + 1):
        m, x = v - u, ln_beta * c * p
        series = float(m) if x == 0.0 else math.expm1(m * x) / math.expm1(x)  # sum_{i<m} e^{x i}
        total += math.exp(ln_beta * c * base) * series
        base += p * m
    return head * total


class PieceRow:
    """Prefix sums over ``m`` of ``exp(k1 m + k2 m (m + 1) / 2)``: one later piece's terms seen from one start."""

    __slots__ = ("head", "k1", "k2", "sums")

    def __init__(self, head: float, k1: float, k2: float) -> None:
        self.head = head  # beta ** ECI(a, s_j): the utility when the piece begins
        self.k1 = k1  # ln(beta) c x (P mass from a to s_j): the delay the earlier pieces keep adding
        self.k2 = k2  # ln(beta) c p_j: the piece's own linear cost
        self.sums: list[float] = []

    def prefix(self, m: int) -> float:
        """``sum_{i=0}^{m}`` of the terms; 0 for ``m < 0``."""
        if m < 0:
            return 0.0
        sums = self.sums
        if m >= len(sums):
            sums = list(sums)  # grown on a copy, then published whole (two threads may grow one row)
            total = sums[-1] if sums else 0.0
            k1, k2 = self.k1, self.k2
            for i in range(len(sums), m + 1):  # one at a time, so the sums never depend on who grew them
                total += math.exp(k1 * i + k2 * (i * (i + 1) // 2))
                sums.append(total)
            self.sums = sums
        return sums[m]


class LinearRows:
    """``PieceRow``s of one linear-cost target, memoised by (piece, start step)."""

    def __init__(self, profile: RateProfile, ln_beta_c: float) -> None:
        self.profile = profile
        self.ln_beta_c = ln_beta_c  # ln(beta) x c
        self._rows: dict[tuple[int, int], PieceRow] = {}

    def row(self, j: int, a: int) -> PieceRow:
        """The row of piece ``j`` (``j > piece_at(a)``) for a gap that opened at step ``a``."""
        hit = self._rows.get((j, a))
        if hit is None:
            s, k = self.profile.starts[j], self.ln_beta_c
            hit = PieceRow(math.exp(k * self.profile.delay_mass(a, s)), k * self.profile.mass(a, s), k * self.profile.p[j])
            if len(self._rows) >= _ROWS_LIMIT:
                self._rows.clear()
            self._rows[(j, a)] = hit
        return hit

    def later_pieces(self, a: int, lo: int, end: int) -> float:
        """``sum`` of ``beta ** ECI(a, t)`` over ``t`` in ``[lo, end]`` beyond the end of ``a``'s piece."""
        starts, n = self.profile.starts, len(self.profile.starts)
        total = 0.0
        for j in range(self.profile.piece_at(a) + 1, n):
            s = starts[j]
            if s >= end:
                break
            hi = end if j + 1 >= n else min(end, starts[j + 1])
            first = max(lo, s + 1)  # t = s itself belongs to the piece before (m = 0 there)
            if first <= hi:
                row = self.row(j, a)
                total += row.head * (row.prefix(hi - s) - row.prefix(first - s - 1))
        return total
