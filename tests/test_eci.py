"""ECI (eq. 2) and utility (eq. 9, 11-12) against hand computations."""

from __future__ import annotations

import math

import pytest

from agentd.model.eci import EventModel, GapTable, UtilityModel, shared_table
from agentd.model.metrics import efficiency, instantaneous_eci, run_metrics

import numpy as np

CONST = EventModel(starts=(0,), p=(1e-4,), linear=False, c=1.0)
LINEAR = EventModel(starts=(0,), p=(1e-4,), linear=True, c=2.0)
PIECES = EventModel(starts=(0, 10), p=(1e-4, 1e-3), linear=False, c=1.0)


def test_constant_cost_gap_is_p_times_length() -> None:
    # Table 5-1: ECI_worst = P_E x idle_worst with the unitary cost.
    assert CONST.gap_eci(0, 138) == pytest.approx(0.0138)
    assert CONST.gap_eci(5, 5) == 0.0


def test_linear_cost_sums_the_detection_delays() -> None:
    # sum_{s=0}^{2} p * c * (3 - s) = p * c * (3 + 2 + 1)
    assert LINEAR.gap_eci(0, 3) == pytest.approx(1e-4 * 2.0 * 6)


def test_piecewise_rate_integrates_each_piece() -> None:
    assert PIECES.gap_eci(5, 15) == pytest.approx(5 * 1e-4 + 5 * 1e-3)


def test_gain_matches_the_definition_for_every_model() -> None:
    um = UtilityModel((CONST, LINEAR, PIECES), beta=0.8)
    for k in range(3):
        for last, obs, end in [(0, 7, 60), (3, 30, 60), (0, 60, 60), (10, 11, 40)]:
            expected = sum(um.utility(k, obs, t) - um.utility(k, last, t) for t in range(obs, end + 1))
            assert um.gain(k, last, obs, end) == pytest.approx(expected, rel=1e-9, abs=1e-15)


def test_gain_rows_give_gain_exactly_for_every_observation_time() -> None:
    # the micro planner reads a child's gain as row[end - done]: the float must be the very same
    lin_pieces = EventModel(starts=(0, 40), p=(1e-4, 1e-3), linear=True, c=2.0)
    um = UtilityModel((CONST, LINEAR, PIECES, lin_pieces), beta=0.8)
    for k in range(4):
        for last, end, length in [(0, 20, 21), (3, 30, 28), (0, 39, 40), (41, 100, 61), (10, 60, 61), (55, 60, 61),
                                  (70, 60, 61), (0, 1500, 61)]:
            um.gain(k, max(last, 0), max(last, 0) + 1, end)  # grow the tables as far as gain itself would
            row = um.gain_row(k, last, end, length)
            if k == 2 or (k == 3 and (last < 40 <= end - 1 or end - last < length)):
                assert row is None  # no table, a rate change inside the gap, or observations before the last one
                continue
            if k == 3 and row is None:  # a piece's table is used only once something grew it that far
                continue
            assert row is not None and len(row) == length, (k, last, end)
            assert row == [um.gain(k, last, end - j, end) for j in range(length)], (k, last, end)
            assert um.gain_row(k, last, end, length) is row  # remembered


def test_utility_models_of_one_process_share_a_models_table() -> None:
    # a batch worker's runs (one Problem each) grow one table; its floats are those of a table of its own
    model = EventModel(starts=(0,), p=(2.5e-4,), linear=False, c=1.0)
    first, second = UtilityModel((model,), beta=0.8), UtilityModel((model, CONST), beta=0.8)
    assert first._tables[0] is second._tables[0] is shared_table(model, 0.8)
    assert UtilityModel((model,), beta=0.7)._tables[0] is not first._tables[0]
    private = GapTable(model=model, beta=0.8)
    for n in (5, 900, 60, 2000):  # grown in another order, to other lengths
        second.gain(0, 0, n // 2, n)
        private.prefix(n // 3)
    n = min(len(private._prefix), len(first._tables[0]._prefix))
    assert n > 600 and private._prefix[:n] == first._tables[0]._prefix[:n]
    assert first.gain_row(0, 10, 500, 61) == private.gain_row(490, 61)


def test_targets_with_one_model_share_its_tables_and_get_the_same_gains() -> None:
    # the tables are shared between equal models: growing one target's must not change another's floats
    lin_pieces = EventModel(starts=(0, 40), p=(1e-4, 1e-3), linear=True, c=2.0)
    models = (CONST, LINEAR, lin_pieces, EventModel(starts=(0,), p=(1e-4,), linear=False, c=1.0), LINEAR, lin_pieces)
    shared = UtilityModel(models, beta=0.8)
    assert shared._tables[0] is shared._tables[3] and shared._tables[1] is shared._tables[4]
    assert shared._pieces[2] is shared._pieces[5] and shared._tables[0] is not shared._tables[1]
    asks = [(0, 7, 60), (3, 300, 900), (0, 60, 60), (41, 45, 100), (10, 11, 40), (5, 900, 2000), (30, 50, 200)]
    for k, twin in [(0, 3), (1, 4), (2, 5)]:
        alone = UtilityModel((models[k],), beta=0.8)  # a table of its own, grown by these asks only
        for last, obs, end in asks:
            shared.gain(twin, last, obs + 3, end + 500)  # the twin grows the shared table first, further
            assert shared.gain(k, last, obs, end) == alone.gain(0, last, obs, end)
            length = min(61, end - last)  # observations after the last one only
            mine, own = shared.gain_row(k, last, end, length), alone.gain_row(0, last, end, length)
            if mine is not None and own is not None:  # a piece's row needs its table grown that far
                assert mine == own


def test_gain_rewards_neglected_targets_and_is_zero_outside_the_window() -> None:
    um = UtilityModel((CONST,), beta=0.8)
    assert um.gain(0, 0, 30, 60) > um.gain(0, 25, 30, 60) > 0
    assert um.gain(0, 0, 61, 60) == 0.0


def test_beta_outside_range_is_rejected() -> None:
    with pytest.raises(ValueError, match="beta"):
        UtilityModel((CONST,), beta=1.5)


def test_run_metrics_from_a_hand_made_log() -> None:
    models = (CONST, CONST)
    log = [(10, 0), (30, 1), (50, 0)]
    m = run_metrics(models, 0.8, log, 60)
    assert m.t_exp == 30
    assert m.idle_worst == 40  # target 0 between 10 and 50
    assert m.eci_worst == pytest.approx(40e-4)
    series = instantaneous_eci(models, log, 60)
    assert series[10] == pytest.approx(1e-4 * (0 + 10))
    assert series[60] == pytest.approx(1e-4 * (10 + 30))
    assert m.eci_mean == pytest.approx(float(np.mean(series[1:])))
    assert 0 < m.utility_worst <= m.utility_mean < 1


def test_never_visited_target_makes_exploration_time_infinite() -> None:
    m = run_metrics((CONST, CONST), 0.8, [(5, 0)], 20)
    assert math.isinf(m.t_exp) and m.idle_worst == 20


def test_efficiency_is_the_ratio_where_defined() -> None:
    e = efficiency(np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, 2.0]))
    assert list(e) == [0.5, 1.0]


def test_gain_rows_memo_is_bounded_and_its_rows_do_not_change(monkeypatch: pytest.MonkeyPatch) -> None:
    import agentd.model.eci as eci

    monkeypatch.setattr(eci, "_ROWS_FLOATS", 200)  # three rows of 61
    table = GapTable(model=CONST, beta=0.8)
    first = table.gain_row(100, 61)
    for b in range(101, 110):
        table.gain_row(b, 61)
        assert table._row_floats <= 200 and len(table._rows) <= 3
    again = table.gain_row(100, 61)
    assert again == first and again is not first  # made again after the memo was dropped: the same floats
