"""The interval of one log's coverage (``coverage_95_position_interval``): as many
independent samples as the errors' correlation leaves, and an interval that holds the
true coverage as often as it claims."""

from __future__ import annotations

import numpy as np
from scipy.special import erf

from pfnav.evaluate.metrics import coverage_interval


def _ar1(rng, n: int, rho: float) -> np.ndarray:
    """A stationary unit-variance AR(1) sequence: an honest filter's normalised error."""
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0]
    for k in range(1, n):
        x[k] = rho * x[k - 1] + np.sqrt(1.0 - rho * rho) * e[k]
    return x


def test_independent_errors_count_each_and_correlated_ones_far_fewer():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(4000)
    u = erf(np.abs(x) / np.sqrt(2.0))
    ci = coverage_interval(u, np.abs(x) <= 1.96)
    assert 0.7 * 4000 <= ci["independent"] <= 1.3 * 4000
    # ρ = 0.98 per sample: |x|'s integrated autocorrelation time is about (1+ρ²)/(1−ρ²)
    # (|x| correlates as ρ^2k at lag k to the leading order) ≈ 25; summed to the first zero
    # of a noisy estimate it reads higher (about 40 on this seed)
    x = _ar1(rng, 4000, 0.98)
    ci = coverage_interval(erf(np.abs(x) / np.sqrt(2.0)), np.abs(x) <= 1.96)
    assert 4000 / 60 <= ci["independent"] <= 4000 / 10


def test_the_interval_holds_the_true_coverage_as_often_as_it_says():
    """Honest errors (AR(1), ρ = 0.95, 600 samples: about 30 independent) over 300 seeds:
    the 95 % interval holds 0.95 in 0.88–0.99 of them (the count of 300 trials has a σ of
    1.3 %; the estimated correlation time adds its own spread)."""
    rng = np.random.default_rng(1)
    held = 0
    for _ in range(300):
        x = _ar1(rng, 600, 0.95)
        ci = coverage_interval(erf(np.abs(x) / np.sqrt(2.0)), np.abs(x) <= 1.959964)
        held += ci["low"] <= 0.95 <= ci["high"]
    assert 0.88 <= held / 300 <= 0.99


def test_an_error_with_no_probability_is_in_the_tail_and_a_constant_series_is_one_sample():
    """A NaN probability (an infinite σ: inf/inf) counts as beyond the region and does not
    make the samples independent; a series that never varies is one sample, not N."""
    rng = np.random.default_rng(2)
    x = _ar1(rng, 2000, 0.95)
    u = erf(np.abs(x) / np.sqrt(2.0))
    inside = np.abs(x) <= 1.96
    clean = coverage_interval(u, inside)
    u[100] = np.nan
    holed = coverage_interval(u, inside)
    assert abs(holed["independent"] - clean["independent"]) < 0.1 * clean["independent"]
    const = coverage_interval(np.ones(500), np.zeros(500, bool))
    assert const["independent"] == 1.0 and const["high"] > 0.7
