"""Peaks-over-threshold tail fits recover known tails and fall back honestly."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("scipy")

from scipy.stats import genpareto  # noqa: E402

from rapt.calibrate.alarms import exposure_needed, poisson_upper  # noqa: E402
from rapt.calibrate.tail import fit_tail  # noqa: E402


@pytest.mark.parametrize("xi", [-0.2, 0.0, 0.25])
def test_tail_fit_recovers_a_known_gpd_quantile(xi):
    """Beyond almost every sample: over five samples of 200,000, the fitted 1e-6 quantile is
    within 10 % of the true one in the median and within 25 % every time."""
    ratios = []
    for seed in range(5):
        x = genpareto.rvs(xi, scale=2.0, size=200_000, random_state=np.random.default_rng(seed))
        fit = fit_tail(x, q=0.95)
        assert fit.fallback is None
        ratios.append(fit.quantile(1e-6) / genpareto.ppf(1 - 1e-6, xi, scale=2.0))
    assert np.median(ratios) == pytest.approx(1.0, abs=0.10)
    assert max(abs(r - 1.0) for r in ratios) < 0.25


def test_exceedance_probability_is_consistent_with_the_quantile():
    fit = fit_tail(np.random.default_rng(0).gumbel(size=50_000), q=0.98)
    for p in (1e-3, 1e-5):
        assert float(fit.sf(fit.quantile(p))) == pytest.approx(p, rel=1e-6)


def test_too_few_excesses_fall_back_to_the_empirical_maximum_and_say_so():
    fit = fit_tail(np.arange(100.0), q=0.95)
    assert fit.fallback is not None and "excesses" in fit.fallback
    assert fit.quantile(1e-9) == 99.0


def test_non_finite_values_are_dropped_and_constant_samples_fall_back():
    x = np.r_[np.ones(1000), np.nan, np.inf]
    fit = fit_tail(x, q=0.5)
    assert fit.n == 1000 and fit.fallback is not None


def test_poisson_bound_and_exposure_follow_the_rule_of_three():
    assert poisson_upper(0, 10.0) == pytest.approx(-math.log(0.05) / 10.0, rel=1e-9)
    assert exposure_needed(0.1) == pytest.approx(29.96, rel=1e-3)
    assert poisson_upper(5, 10.0) > 0.5
