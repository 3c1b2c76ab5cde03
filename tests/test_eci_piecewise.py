"""Piecewise-in-time p_e: the closed-form ECI and window gain against exact arithmetic and today's step-by-step sums."""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

from hypothesis import example, given, settings, strategies as st

from agentd.model.eci import EventModel, UtilityModel
from agentd.model.rates import LinearRows, RateProfile

EPS = 2.0**-52


def stepwise_eci(m: EventModel, last: int, t: int) -> float:
    """ECI as the code summed it before the closed forms: one float term per step."""
    def p_at(s: int) -> float:
        value = m.p[0]
        for start, v in zip(m.starts, m.p):
            if s >= start:
                value = v
            else:
                break
        return value
    return sum(p_at(s) * (m.c * (t - s) if m.linear else m.c) for s in range(last, t))


def stepwise_gain(m: EventModel, beta: float, last: int, obs: int, end: int) -> float:
    """The window gain as the code summed it before: one utility difference per step."""
    return sum(beta ** stepwise_eci(m, obs, t) - beta ** stepwise_eci(m, last, t) for t in range(obs, end + 1))


def exact_eci(m: EventModel, last: int, t: int) -> Fraction:
    """ECI in exact rational arithmetic from the model's float parameters."""
    def p_at(s: int) -> Fraction:
        j = max(i for i, start in enumerate(m.starts) if s >= start) if s >= m.starts[0] else 0
        return Fraction(m.p[j])
    c = Fraction(m.c)
    return sum((p_at(s) * (c * (t - s) if m.linear else c) for s in range(last, t)), Fraction(0))


def exact_gain(m: EventModel, beta: float, last: int, obs: int, end: int) -> Decimal:
    """The window gain to 40 significant digits (exact ECI, Decimal exp/ln)."""
    with localcontext() as ctx:
        ctx.prec = 40
        ln_b = Decimal(beta).ln()

        def u(f: Fraction) -> Decimal:
            return (Decimal(f.numerator) / Decimal(f.denominator) * ln_b).exp()
        return sum((u(exact_eci(m, obs, t)) - u(exact_eci(m, last, t)) for t in range(obs, end + 1)), Decimal(0))


@st.composite
def piecewise_models(draw: st.DrawFn, linear: bool | None = None) -> EventModel:
    """A random piecewise-constant model with 2-5 pieces over the first few hundred steps."""
    n = draw(st.integers(2, 5))
    gaps = draw(st.lists(st.integers(1, 120), min_size=n - 1, max_size=n - 1))
    starts = [0]
    for g in gaps:
        starts.append(starts[-1] + g)
    p = draw(st.lists(st.one_of(st.just(0.0), st.floats(1e-6, 0.05)), min_size=n, max_size=n))
    lin = draw(st.booleans()) if linear is None else linear
    c = draw(st.floats(0.01, 5.0))
    return EventModel(starts=tuple(starts), p=tuple(p), linear=lin, c=c)


@st.composite
def questions(draw: st.DrawFn) -> tuple[int, int, int]:
    """(last, obs, window_end) as a planner asks: last <= obs <= end, end - obs within a window."""
    last = draw(st.integers(0, 400))
    obs = last + draw(st.integers(0, 150))
    end = obs + draw(st.integers(0, 120))
    return last, obs, end


betas = st.floats(0.05, 1.0)


@settings(max_examples=300, deadline=None)
@given(piecewise_models(), st.integers(0, 500), st.integers(0, 300))
def test_closed_form_eci_equals_the_step_sum(m: EventModel, last: int, gap: int) -> None:
    t = last + gap
    assert math.isclose(m.gap_eci(last, t), stepwise_eci(m, last, t), rel_tol=1e-12, abs_tol=1e-300)


@settings(max_examples=60, deadline=None)
@given(piecewise_models(linear=False), questions(), betas)
def test_constant_cost_gain_is_exact_to_1e12_relative(m: EventModel, q: tuple[int, int, int], beta: float) -> None:
    # a product of positive closed forms: nothing cancels, so relative accuracy holds even for tiny gains
    last, obs, end = q
    got = UtilityModel((m,), beta).gain(0, last, obs, end)
    want = exact_gain(m, beta, last, obs, end)
    assert abs(Decimal(got) - want) <= Decimal(1e-12) * abs(want)


@settings(max_examples=60, deadline=None)
@given(piecewise_models(linear=True), questions(), betas)
@example(EventModel(starts=(0, 1), p=(0.0, 0.03125), linear=True, c=1.0), (0, 19, 74), 0.9999999999999999)
def test_linear_cost_gain_matches_exact_arithmetic(m: EventModel, q: tuple[int, int, int], beta: float) -> None:
    # with-minus-without sums of utilities <= 1, as the stationary table does: the error is bounded
    # by the float noise of the sums, not relative to a tiny difference. Each of the n summed steps
    # rounds a running sum of up to n utilities (an ulp of up to n x EPS), so two sums err by at most
    # about n^2 x EPS (4 x EPS x n, "a few ulps per step", failed at n = 76 by 3%: 7.0e-14 for 6.8e-14)
    last, obs, end = q
    got = UtilityModel((m,), beta).gain(0, last, obs, end)
    want = exact_gain(m, beta, last, obs, end)
    n = end - last + 2
    assert abs(Decimal(got) - want) <= Decimal(1e-12) * abs(want) + Decimal(EPS * n * n)


@settings(max_examples=200, deadline=None)
@given(piecewise_models(), questions(), betas)
def test_gain_equals_the_step_by_step_sum(m: EventModel, q: tuple[int, int, int], beta: float) -> None:
    # today's double sum carries its own float noise of a few ulps per step; within that, the same number
    last, obs, end = q
    got = UtilityModel((m,), beta).gain(0, last, obs, end)
    assert math.isclose(got, stepwise_gain(m, beta, last, obs, end), rel_tol=1e-12,
                        abs_tol=8 * EPS * (end - last + 2))


@settings(max_examples=100, deadline=None)
@given(piecewise_models(), st.lists(questions(), min_size=2, max_size=12), betas)
def test_memoised_rows_give_the_same_answer_in_any_call_order(
        m: EventModel, qs: list[tuple[int, int, int]], beta: float) -> None:
    fresh = [UtilityModel((m,), beta).gain(0, *q) for q in qs]
    shared = UtilityModel((m,), beta)
    assert [shared.gain(0, *q) for q in reversed(qs)][::-1] == fresh


def test_gain_outside_the_window_is_zero_and_an_observation_now_gains_nothing() -> None:
    m = EventModel(starts=(0, 10), p=(1e-4, 1e-3), linear=True, c=2.0)
    um = UtilityModel((m, EventModel(starts=(0, 10), p=(1e-4, 1e-3), linear=False, c=1.0)), beta=0.8)
    for k in (0, 1):
        assert um.gain(k, 0, 61, 60) == 0.0
        assert um.gain(k, 30, 30, 60) == 0.0
        assert um.gain(k, 0, 30, 60) > um.gain(k, 20, 30, 60) > 0


def test_pieces_split_at_rate_changes() -> None:
    r = RateProfile((0, 10, 25), (1.0, 2.0, 3.0))
    assert list(r.pieces(5, 30)) == [(5, 10, 1.0), (10, 25, 2.0), (25, 30, 3.0)]
    assert list(r.pieces(12, 12)) == []
    assert r.mass(5, 30) == 5 * 1.0 + 15 * 2.0 + 5 * 3.0
    assert r.delay_mass(8, 11) == 1.0 * (3 + 2) + 2.0 * 1


def test_linear_rows_sum_the_later_pieces_and_stay_bounded() -> None:
    r = RateProfile((0, 10, 50), (1e-3, 2e-2, 5e-3))
    rows = LinearRows(r, math.log(0.8) * 2.0)
    want = sum(0.8 ** (2.0 * r.delay_mass(3, t)) for t in range(40, 201))  # t = 40..50 in piece 1, the rest in 2
    assert math.isclose(rows.later_pieces(3, 40, 200), want, rel_tol=1e-13)
    for a in range(5000):
        rows.row(1, a % 10 - 10).prefix(3)
        rows.row(2, a).prefix(3)
    assert len(rows._rows) <= 4096
