"""Expected cost of ignorance (eq. 2) and target utility (eq. 9), in whole steps.

Theory of operation. Time is discrete: step ``s`` covers ``[s, s+1)``. A target
whose last completed observation is at step ``L`` accrues, by step ``t``,

    ECI(L, t) = sum_{s=L}^{t-1} P(s) * C(t - s)            (eq. 2, discretized)

where ``P(s)`` is the event probability in step ``s`` (``p_e × step_s``) and
``C(d)`` the cost of an event detected ``d`` steps late (constant ``c`` or
linear ``c × d × step_s``). The utility of the target at ``t`` is
``beta ** ECI(L, t)`` (eq. 9, "since the last observation" reading; see
docs/MODEL.md). When ``P`` is constant in time, ``ECI(L, t)`` depends only on
the gap ``n = t - L``; ``GapTable`` then caches ``beta ** ECI(n)`` and its
prefix sums so the planner's marginal gains are O(1) lookups. A piecewise
``P`` uses the closed forms of ``agentd.model.rates`` instead of summing step
by step (O(pieces spanned) per call, amortised O(1) for a linear cost).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

from agentd.model.mission import Mission, Target
from agentd.model.rates import LinearRows, RateProfile, constant_cost_gain

# floats of gain rows a GapTable remembers before its memo is dropped (GapTable.gain_row): about 2 MB.
# paper-5.3's 1000-step runs ask some 1060 gaps of 61 steps (65k floats) and keep them all; a daemon
# whose unobserved targets move the gap every epoch starts over now and then
_ROWS_FLOATS = 1 << 16


@dataclass(frozen=True, kw_only=True)
class EventModel:
    """One target's event model in step units."""

    starts: tuple[int, ...]  # step at which each P piece begins (first is 0)
    p: tuple[float, ...]  # probability per step of each piece
    linear: bool
    c: float  # constant: cost per event; linear: cost per event per step of delay

    @classmethod
    def from_target(cls, target: Target, step_s: float) -> "EventModel":
        starts = tuple(int(math.floor(s / step_s)) for s in target.p_e.starts)
        p = tuple(v * step_s for v in target.p_e.values)
        linear = target.cost.kind == "linear"
        c = target.cost.c * (step_s if linear else 1.0)
        return cls(starts=starts, p=p, linear=linear, c=c)

    @property
    def stationary(self) -> bool:
        return len(self.p) == 1

    @cached_property
    def profile(self) -> RateProfile:
        """The piecewise rate with its closed-form sums (built once per model)."""
        return RateProfile(self.starts, self.p)

    def p_at(self, s: int) -> float:
        """The event probability of step ``s``."""
        return self.p[self.profile.piece_at(s)]

    def cost(self, d: int) -> float:
        return self.c * d if self.linear else self.c

    def gap_eci(self, last: int, t: int) -> float:
        """ECI accrued from the observation completed at ``last`` up to step ``t``."""
        n = t - last
        if n <= 0:
            return 0.0
        if self.stationary:
            p = self.p[0]
            return p * self.c * (n * (n + 1) / 2.0 if self.linear else n)
        if self.linear:
            return self.c * self.profile.delay_mass(last, t)
        return self.c * self.profile.mass(last, t)


@dataclass
class GapTable:
    """Cached ``beta ** ECI(gap)`` and prefix sums for a stationary event model."""

    model: EventModel
    beta: float
    _prefix: list[float] = field(default_factory=list)  # _prefix[n] = sum_{j<=n} beta ** ECI(j)
    _rows: dict[tuple[int, int], list[float]] = field(default_factory=dict, repr=False, compare=False)  # gain_row
    _row_floats: int = field(default=0, repr=False, compare=False)  # floats held by _rows

    def _grow(self, n: int) -> None:
        """Extend the sums to ``n`` on a copy, then publish it: the daemon's planner thread and its
        event loop may grow one table at once (targets of one model share it), and a reader
        holds either the old list or the new, each of them whole."""
        ln_beta = math.log(self.beta)
        prefix = list(self._prefix)
        total = prefix[-1] if prefix else 0.0
        for j in range(len(prefix), n + 1):
            total += math.exp(ln_beta * self.model.gap_eci(0, j))
            prefix.append(total)
        self._prefix = prefix

    def prefix(self, n: int) -> float:
        """sum_{j=0}^{n} beta ** ECI(j); 0 for n < 0."""
        if n < 0:
            return 0.0
        if n >= len(self._prefix):
            self._grow(max(n, 2 * len(self._prefix)))
        return self._prefix[n]

    def gain_row(self, b: int, length: int) -> list[float]:
        """``row[j]``: ``UtilityModel.gain`` for an observation ``j`` steps before the window's end, ``b``
        steps after the last one, for ``j = 0..length-1``: the float ``gain`` returns, by the same
        arithmetic (``prefix(j) - (prefix(b) - prefix(b - j - 1))``).

        Remembered per ``(b, length)``: the gaps of a planning call's candidates recur call after
        call (every vehicle, every round, every epoch until a target is seen again), and the micro
        planner then reads a child's gain as one list item. The memo is dropped when its rows
        would hold more than ``_ROWS_FLOATS`` floats (a daemon's unobserved target moves ``b`` on
        every epoch).
        """
        key = (b, length)
        row = self._rows.get(key)
        if row is None:
            self.prefix(max(b, length - 1))  # grown once to the largest index read below
            pre = self._prefix
            pb = pre[b] if b >= 0 else 0.0  # prefix() of a negative index (a last observation after the window)
            # b - j - 1 < 0 (an observation at or before the last one): prefix() is 0.0 there
            row = [pre[j] - (pb - (pre[b - j - 1] if j < b else 0.0)) for j in range(length)]
            if self._row_floats + length > _ROWS_FLOATS:
                self._rows.clear()
                self._row_floats = 0
            self._rows[key] = row
            self._row_floats += length
        return row


_SHARED_TABLES: dict[tuple[EventModel, float], GapTable] = {}
_SHARED_LIMIT = 64  # distinct (model, beta) tables kept before the memo is dropped


def shared_table(model: EventModel, beta: float) -> GapTable:
    """The process's one ``GapTable`` for a stationary ``model`` and ``beta``.

    Its contents are a function of the two alone (``_grow`` continues the same running
    sum, so every entry is the same float whenever and by whom it is grown): sharing it
    changes no number, and saves growing the sums and building the gain rows again for
    every ``Problem`` (each run of a batch experiment builds one).
    """
    key = (model, beta)
    table = _SHARED_TABLES.get(key)
    if table is None:
        if len(_SHARED_TABLES) >= _SHARED_LIMIT:
            _SHARED_TABLES.clear()
        table = _SHARED_TABLES.setdefault(key, GapTable(model=model, beta=beta))
    return table


class UtilityModel:
    """Marginal window utility of observing a target (eq. 9, 11, 12) for every target."""

    def __init__(self, models: tuple[EventModel, ...], beta: float) -> None:
        if not 0.0 < beta <= 1.0:
            raise ValueError(f"beta must be in (0, 1], got {beta}")
        self.models = models
        self.beta = beta
        # Targets with equal event models share one table (its sums depend on the model alone,
        # whoever grows it and in whatever order): a mission has a handful of distinct models (the
        # paper's 20 targets one, the 16 x 200 mission eight), so the planner's lookups stay in a
        # few small tables instead of one per target, and each is grown once. For the same reason
        # every UtilityModel of one process shares them (shared_table): a batch worker's runs of one
        # scenario, or a daemon's mission revisions, grow the sums and gain rows once.
        distinct = dict.fromkeys(models)  # each model once, in order
        tables = {m: shared_table(m, beta) for m in distinct if m.stationary}
        pieces = {m: _LinearPieces(m, beta) for m in distinct if not m.stationary and m.linear}
        self._tables = tuple(tables.get(m) for m in models)
        self._ln_beta = math.log(beta)
        self._pieces = tuple(pieces.get(m) for m in models)
        # per piece of a constant-cost model: x = ln(beta) c p and 1 / expm1(x), for the one-piece fast path
        self._x = tuple(tuple(self._ln_beta * m.c * p for p in m.p) for m in models)
        self._inv = tuple(tuple(0.0 if x == 0.0 else 1.0 / math.expm1(x) for x in xs) for xs in self._x)

    def utility(self, k: int, last: int, t: int) -> float:
        """Eq. 9: ``beta ** ECI_k(last, t)``."""
        return self.beta ** self.models[k].gap_eci(last, t)

    def gain(self, k: int, last: int, obs: int, window_end: int) -> float:
        """Eq. 11 summed over the window (eq. 12's term for target k).

        The utility target ``k`` gains over steps ``obs..window_end`` when an
        observation completes at ``obs`` instead of leaving it unobserved since
        ``last``. Zero when ``obs`` falls outside the window.
        """
        if obs > window_end:
            return 0.0
        table = self._tables[k]
        if table is not None:
            pre, b, c = table._prefix, window_end - last, obs - last - 1
            if 0 <= c and b < len(pre):  # the planner's hot path: three cached sums, the same arithmetic
                return pre[window_end - obs] - (pre[b] - pre[c])
            with_obs = table.prefix(window_end - obs)
            without = table.prefix(window_end - last) - table.prefix(obs - last - 1)
            return with_obs - without
        if last > obs:  # not a planner's question (observations complete after the last one); defined anyway
            return self.direct_gain(k, last, obs, window_end)
        model = self.models[k]
        if not model.linear:
            starts = model.starts
            j = model.profile.piece_at(last)
            if j + 1 >= len(starts) or window_end < starts[j + 1]:  # last .. window_end in one piece
                x, m = self._x[k][j], window_end + 1 - obs
                if x == 0.0:
                    return 0.0
                return -math.expm1(x * (obs - last)) * (math.expm1(m * x) * self._inv[k][j])
            return constant_cost_gain(model.profile, model.c, self._ln_beta, last, obs, window_end)
        pieces = self._pieces[k]
        assert pieces is not None
        j = pieces.profile.same_piece(last, window_end)
        if j is not None:  # no rate change since the last observation: that piece's table, as stationary
            pre, b, c = pieces.tables[j]._prefix, window_end - last, obs - last - 1
            if 0 <= c and b < len(pre):
                return pre[window_end - obs] - (pre[b] - pre[c])
        return pieces.window_sum(obs, obs, window_end) - pieces.window_sum(last, obs, window_end)

    def gain_row(self, k: int, last: int, window_end: int, length: int) -> list[float] | None:
        """``row[j] == gain(k, last, window_end - j, window_end)`` for ``j = 0..length-1``, the same float.

        For a caller that asks about many observation times in one window (the micro
        planner reads a child's gain as ``row[window_end - done]``). A stationary
        target's row comes from its ``GapTable`` (``GapTable.gain_row``, remembered);
        a piecewise linear-cost one's only while ``last .. window_end`` lies in one
        piece whose table already reaches ``window_end - last`` and every ``j`` of the
        row is an observation after ``last`` (``gain``'s fast path for it); None
        otherwise: call ``gain``.
        """
        table = self._tables[k]
        if table is not None:
            return table.gain_row(window_end - last, length)
        pieces = self._pieces[k]
        j = None if pieces is None else pieces.profile.same_piece(last, window_end)
        if j is None:
            return None
        table, b = pieces.tables[j], window_end - last
        if not length <= b < len(table._prefix):
            return None
        return table.gain_row(b, length)

    def direct_gain(self, k: int, last: int, obs: int, window_end: int) -> float:
        """``gain`` by its definition, one utility per step (the reference the fast forms are tested against)."""
        if obs > window_end:
            return 0.0
        return sum(self.utility(k, obs, t) - self.utility(k, last, t) for t in range(obs, window_end + 1))


class _LinearPieces:
    """Window sums of ``beta ** ECI(a, t)`` for a linear-cost target with a piecewise rate."""

    def __init__(self, model: EventModel, beta: float) -> None:
        self.profile = model.profile
        c = model.c
        # inside one piece the model is stationary: that rate's table answers in O(1)
        self.tables = tuple(GapTable(model=EventModel(starts=(0,), p=(p,), linear=True, c=c), beta=beta)
                            for p in model.p)
        self.rows = LinearRows(model.profile, math.log(beta) * c)

    def window_sum(self, a: int, lo: int, end: int) -> float:
        """``sum_{t=lo}^{end} beta ** ECI(a, t)`` for ``a <= lo``."""
        starts = self.profile.starts
        j = self.profile.piece_at(a)
        table = self.tables[j]
        if j + 1 >= len(starts) or end <= starts[j + 1]:  # every step a..end-1 has piece j's rate
            return table.prefix(end - a) - table.prefix(lo - a - 1)
        own = 0.0 if lo > starts[j + 1] else table.prefix(starts[j + 1] - a) - table.prefix(lo - a - 1)
        return own + self.rows.later_pieces(a, lo, end)


def event_models(mission: Mission) -> tuple[EventModel, ...]:
    """The step-unit event model of every target, in mission order."""
    return tuple(EventModel.from_target(t, mission.step_s) for t in mission.targets)
