"""Truncated-normal quantile of the chance constraints, against scipy."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from solver.model import truncated_quantile


@pytest.mark.parametrize("gamma", [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.0])
@pytest.mark.parametrize("lower", [-math.inf, -6.0, -4.0, -1.0])
def test_quantile_matches_scipy(gamma, lower):
    expected = stats.truncnorm.ppf(gamma, lower, 3.0)
    assert truncated_quantile(gamma, lower=lower) == pytest.approx(expected, abs=1e-9)


def test_gamma_one_is_three_sigma_not_infinite():
    assert truncated_quantile(1.0) == pytest.approx(3.0)
    assert math.isfinite(truncated_quantile(1.0))


def test_truncation_pulls_the_quantile_below_the_normal_one():
    q = truncated_quantile(0.9)
    assert q < stats.norm.ppf(0.9)
    assert q == pytest.approx(stats.norm.ppf(0.9 * stats.norm.cdf(3.0)))


@pytest.mark.parametrize("gamma", [0.0, -0.1, 1.01, float("nan")])
def test_gamma_outside_unit_interval_is_rejected(gamma):
    with pytest.raises(ValueError, match="gamma"):
        truncated_quantile(gamma)
