"""The 3-D 95 % region: the χ²₂ ellipse of the north–east covariance (coverage) and the radius
of the circle that holds 95 % of the 2-D Gaussian (the report's bound), on samples drawn from
known 2 × 2 Gaussians."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.pipeline.score import R95_PER_SIGMA, inside_95_h, radius_95_h

# (σ_n, σ_e, correlation): round, anisotropic, strongly correlated, nearly degenerate
CASES = [(1.0, 1.0, 0.0), (5.0, 0.3, 0.0), (2.0, 1.0, 0.95), (0.2, 3.0, -0.8), (4.0, 4.0, 0.999)]
N = 40_000
# binomial: the share of N draws inside a 95 % region has σ = √(0.95·0.05/N) = 0.0011;
# 4σ either way, so that a right region fails once in ~16 000 runs (fixed seeds: never)
TOL = 4.0 * math.sqrt(0.95 * 0.05 / N)


def _draw(rng, sn, se, rho):
    cov = np.array([[sn * sn, rho * sn * se], [rho * sn * se, se * se]])
    e = rng.multivariate_normal(np.zeros(2), cov, size=N)
    return e, np.full(N, cov[0, 0]), np.full(N, cov[1, 1]), np.full(N, cov[0, 1])


@pytest.mark.parametrize("case", CASES)
def test_the_chi2_ellipse_holds_95_percent_of_any_2d_gaussian(case):
    rng = np.random.default_rng(CASES.index(case))
    e, vn, ve, cne = _draw(rng, *case)
    inside = inside_95_h(e[:, 0], e[:, 1], vn, ve, cne)
    assert abs(inside.mean() - 0.95) < TOL, inside.mean()
    # the circle the old rule drew (2.448 × the root mean of the two variances) holds 95 %
    # only of a round Gaussian: on the others it is off by far more than the tolerance
    old = np.hypot(e[:, 0], e[:, 1]) <= R95_PER_SIGMA * np.sqrt(0.5 * (vn + ve))
    if case[0] != case[1] or case[2] != 0.0:
        assert abs(old.mean() - 0.95) > 5 * TOL, old.mean()


@pytest.mark.parametrize("case", CASES)
def test_the_reported_radius_holds_95_percent_of_the_horizontal_error(case):
    rng = np.random.default_rng(100 + CASES.index(case))
    e, vn, ve, cne = _draw(rng, *case)
    rho = radius_95_h(vn[:1], ve[:1], cne[:1])[0]
    inside = np.hypot(e[:, 0], e[:, 1]) <= rho
    assert abs(inside.mean() - 0.95) < TOL, (rho, inside.mean())


def test_the_radius_has_the_closed_forms_it_must():
    # round: √χ²₂(0.95)·σ; all on one axis: 1.96σ; and it does not depend on the axes' order
    assert radius_95_h(np.array([4.0]), np.array([4.0]), np.zeros(1))[0] == pytest.approx(
        2.0 * R95_PER_SIGMA, rel=1e-6
    )
    assert radius_95_h(np.array([9.0]), np.zeros(1), np.zeros(1))[0] == pytest.approx(
        3.0 * 1.959964, rel=1e-6
    )
    a = radius_95_h(np.array([5.0]), np.array([1.0]), np.array([1.5]))
    b = radius_95_h(np.array([1.0]), np.array([5.0]), np.array([-1.5]))
    assert a[0] == pytest.approx(b[0], rel=1e-9)
    assert radius_95_h(np.zeros(1), np.zeros(1), np.zeros(1))[0] == 0.0


def test_the_radius_is_right_for_nearly_flat_ellipses():
    """Between a round and a flat Gaussian the radius grows with λ₂/λ₁ and never leaves
    [1.96, 2.448]·√λ₁; at λ₂/λ₁ = 10⁻³ and 10⁻² it is the 95 % quantile of |e| (the
    quantile of 4·10⁶ draws: σ ≈ 0.001, so 0.004 is 4σ). A review found 1.9580 for every
    ratio from 10⁻¹¹ to 10⁻³ (the old quadrature could not resolve so thin an integrand),
    below the 1.96 no 95 % circle can be under."""
    ratios = np.array([1.0, 0.3, 0.1, 1e-2, 1e-3, 1e-4, 1e-6, 1e-8, 1e-11, 0.0])
    rho = radius_95_h(np.ones(ratios.size), ratios, np.zeros(ratios.size))
    assert np.all(np.diff(rho) <= 1e-12)
    assert np.all(rho >= 1.959964 - 1e-9) and np.all(rho <= R95_PER_SIGMA + 1e-9)
    rng = np.random.default_rng(7)
    for r in (1e-2, 1e-3):
        e = rng.standard_normal((4_000_000, 2)) * np.sqrt([1.0, r])
        q = np.quantile(np.hypot(e[:, 0], e[:, 1]), 0.95)
        assert abs(radius_95_h(1.0, r, 0.0) - q) < 0.004, (r, q)


def test_the_coverage_is_split_at_the_outage_windows():
    # 100 s at 10 Hz, one 20 s window from 30 s after the first fix (t_first 5 s): inside
    # it every other sample misses its region, outside none does
    from pfnav.evaluate.outages import Outage
    from pfnav.pipeline.score import coverage_split

    t = np.arange(0.0, 100.0, 0.1)
    w = (t >= 35.0) & (t < 55.0)
    inside = ~(w & (np.arange(t.size) % 2 == 0))
    ok = np.ones(t.size, bool)
    s = coverage_split(t, inside, ok, [Outage(30.0, 20.0)], 5.0)
    assert s["in_outages"] == pytest.approx(0.5)
    assert s["outside_outages"] == 1.0
    assert s["share_in_outages"] == pytest.approx(0.2)
    # the whole run's coverage is their mixture by the share
    assert np.mean(inside) == pytest.approx(0.2 * 0.5 + 0.8 * 1.0)
    assert coverage_split(t, inside, ok, [], 5.0) is None
