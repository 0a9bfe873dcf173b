"""Forecast alignment (lead time, clip, persistence): one function, pinned on the cases the
run check, the worker, the plan and the closed loop's window relied on before it was shared."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from solver.forecast import AlignmentError, InflowForecast, align, lead_steps

REF = datetime(2005, 10, 19, tzinfo=UTC)


def test_lead_steps_counts_steps_from_the_reference_time() -> None:
    assert lead_steps(REF, REF, 300.0) == 0.0
    assert lead_steps(REF, REF + timedelta(minutes=25), 300.0) == 5.0
    assert lead_steps(REF, REF + timedelta(seconds=450), 300.0) == 1.5
    assert lead_steps(REF, REF - timedelta(minutes=5), 300.0) == -1.0


@pytest.mark.parametrize(
    ("lead", "steps", "horizon", "k", "rows", "covered"),
    [
        (0.0, 10, 4, 0, [0, 1, 2, 3], 4),
        (1.5, 10, 4, 1, [1, 2, 3, 4], 4),  # inside a step: the row that contains it
        (2.9999999999, 10, 3, 3, [3, 4, 5], 3),  # round-off below a boundary counts as on it
        (-1e-10, 10, 2, 0, [0, 1], 2),
        (8.0, 10, 4, 8, [8, 9, 9, 9], 2),  # past the end: the last row is repeated
        (9.99, 10, 3, 9, [9, 9, 9], 1),
    ],
)
def test_align_finds_the_row_and_persists_past_the_end(
    lead: float, steps: int, horizon: int, k: int, rows: list[int], covered: int
) -> None:
    a = align(lead, steps, horizon)
    assert a.k == k and a.rows.tolist() == rows and a.covered == covered
    assert a.persisted == (covered < horizon)


@pytest.mark.parametrize(
    ("lead", "steps", "kwargs", "reason"),
    [
        (-0.5, 10, {}, "before"),
        (-2e-9, 10, {}, "before"),
        (10.0, 10, {}, "ended"),
        (12.3, 10, {}, "ended"),
        (1.5, 10, {"on_grid": True}, "off_grid"),
        (-1.0, 10, {"on_grid": True}, "before"),
        (10.0, 10, {"on_grid": True}, "ended"),
    ],
)
def test_align_refuses_times_the_forecast_does_not_cover(
    lead: float, steps: int, kwargs: dict, reason: str
) -> None:
    with pytest.raises(AlignmentError) as err:
        align(lead, steps, 4, **kwargs)
    assert err.value.reason == reason


def test_on_grid_takes_the_nearest_boundary_within_round_off() -> None:
    assert align(3.0000000005, 10, 2, on_grid=True).k == 3
    assert align(2.9999999995, 10, 2, on_grid=True).k == 3
    assert align(4.0, 6, 5, on_grid=True).covered == 2


def test_past_end_allows_rows_beyond_the_forecast() -> None:
    a = align(12, 10, 3, past_end=True)
    assert a.k == 12 and a.rows.tolist() == [9, 9, 9] and a.covered == 0 and a.persisted


def test_window_is_the_aligned_rows() -> None:
    mean = np.arange(12.0).reshape(6, 2)
    fc = InflowForecast(("a", "b"), mean, mean / 10)
    np.testing.assert_array_equal(fc.window(4, 4).mean, mean[[4, 5, 5, 5]])
    np.testing.assert_array_equal(fc.window(0, 2).std, mean[[0, 1]] / 10)
    np.testing.assert_array_equal(fc.window(9, 2).mean, mean[[5, 5]])
