"""The one resample-and-roughen step (:func:`pfnav.filters.resampling.resample_and_roughen`):
Gordon's jitter is K·E·N^(−1/d) per column, Liu–West's kernel shrinkage keeps the weighted mean
and covariance of a correlated cloud (the shrinkage it replaced did not), and with roughening
off the filters run as they did before it, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.filters.resampling import (
    RESAMPLER_CODES,
    ROUGHEN_GORDON,
    ROUGHEN_LIU_WEST,
    ROUGHEN_OFF,
    draw_ancestors,
    liu_west_coefficients,
    resample_and_roughen,
)

N = 20_000
COV = np.array([[1.0, 0.9, 0.3], [0.9, 1.0, 0.2], [0.3, 0.2, 0.5]])


def correlated_cloud(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """N particles in 5 columns, columns 1–3 correlated (ρ up to 0.9), with unequal weights
    (a likelihood on column 1: the weighted moments differ from the unweighted ones)."""
    rng = np.random.default_rng(seed)
    x = np.zeros((N, 5))
    x[:, 1:4] = rng.standard_normal((N, 3)) @ np.linalg.cholesky(COV).T + [3.0, -1.0, 0.2]
    x[:, 0] = rng.standard_normal(N)
    x[:, 4] = x[:, 1]  # a statistic that must move with column 1 (the coupling)
    lw = -0.5 * (x[:, 1] - 3.8) ** 2 / 0.5
    w = np.exp(lw - lw.max())
    return x, w / w.sum()


def weighted_moments(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mu = w @ x
    dev = x - mu
    return mu, (dev * w[:, None]).T @ dev


def old_variance_preserving(x, w, cols, k, rng):
    """The shrinkage before #22, restated: per column, copies pulled towards their unweighted
    mean by a factor sized so that Gordon's jitter restores the pre-resampling variance."""
    var_pre = [w @ (x[:, j] - w @ x[:, j]) ** 2 for j in cols]
    idx = draw_ancestors(RESAMPLER_CODES["systematic"], w, rng)
    x = x[idx].copy()
    n = x.shape[0]
    for c, j in enumerate(cols):
        mu = x[:, j].mean()
        sig = k * (x[:, j].max() - x[:, j].min()) * n ** (-1.0 / len(cols))
        var = x[:, j].var()
        if sig * sig >= var_pre[c]:
            sig, shrink = math.sqrt(var_pre[c]), 0.0
        else:
            shrink = math.sqrt((var_pre[c] - sig * sig) / var)
        x[:, j] = mu + shrink * (x[:, j] - mu) + sig * rng.standard_normal(n)
    return x


def test_liu_west_keeps_the_weighted_mean_and_covariance_of_a_correlated_cloud():
    x, w = correlated_cloud()
    cols = np.array([1, 2, 3])
    mu0, v0 = weighted_moments(x[:, cols], w)
    # a large jitter (δ = 0.75: a = 0.83, h² = 0.31), so that a kernel that scaled
    # correlations unevenly would show it
    a, h2 = liu_west_coefficients(0.75)
    assert a == pytest.approx(0.8333333333) and h2 == pytest.approx(1 - a * a)
    sd0 = np.sqrt(np.diag(v0))
    y = x.copy()
    rng = np.random.default_rng(1)
    resample_and_roughen(y, w, cols, RESAMPLER_CODES["systematic"], ROUGHEN_LIU_WEST, 0.2, a,
                         1, 4, 1.0, rng)  # fmt: skip
    mu1 = y[:, cols].mean(axis=0)
    v1 = np.cov(y[:, cols].T, bias=True)
    # Monte Carlo: the new mean's standard error is sd/√N (0.007 sd), a covariance entry's
    # about √((1 + ρ²)/N) sd·sd (0.01); 4 and 5 of them
    np.testing.assert_array_less(np.abs(mu1 - mu0) / sd0, 4.0 / math.sqrt(N) + 0.0)
    np.testing.assert_array_less(np.abs(v1 - v0) / np.outer(sd0, sd0), 5 * 1.4 / math.sqrt(N))
    # the coupled statistic moved with column 1, by the same amount
    np.testing.assert_allclose(y[:, 4] - y[:, 1], 0.0, atol=1e-12)
    # the shrinkage it replaced, with a comparable jitter (K = 2: σ ≈ 0.6 sd), keeps each
    # variance but not the correlations (ρ₁₂ 0.9 → 0.77 measured)
    z = old_variance_preserving(x, w, [1, 2, 3], 2.0, np.random.default_rng(1))
    v_old = np.cov(z[:, cols].T, bias=True)
    rho = v0[0, 1] / (sd0[0] * sd0[1])
    rho_old = v_old[0, 1] / math.sqrt(v_old[0, 0] * v_old[1, 1])
    rho_new = v1[0, 1] / math.sqrt(v1[0, 0] * v1[1, 1])
    assert abs(rho_new - rho) < 0.01 and abs(rho_old - rho) > 0.05, (rho, rho_new, rho_old)


@pytest.mark.parametrize("cols", [[3], [1, 2, 3], [0, 1, 2, 3, 4]], ids=["d1", "d3", "d5"])
def test_gordon_jitter_is_k_e_n_to_the_minus_one_over_d(cols):
    x, w = correlated_cloud(2)
    cols = np.array(cols)
    k = 0.5
    rng = np.random.default_rng(3)
    y = x.copy()
    idx = resample_and_roughen(y, w, cols, RESAMPLER_CODES["stratified"], ROUGHEN_GORDON, k, 1.0,
                               2, 0, -1.0, rng)  # fmt: skip
    copies = x[idx]
    d = cols.size
    for j in cols:
        jitter = y[:, j] - copies[:, j]
        if j == 0:
            jitter = jitter - (-1.0) * (y[:, 2] - copies[:, 2])  # the coupling from column 2
        expect = k * (copies[:, j].max() - copies[:, j].min()) * N ** (-1.0 / d)
        # the sample σ of N normals has a relative standard error of 1/√(2N) = 0.5 %
        assert np.std(jitter) == pytest.approx(expect, rel=0.03), (j, d)
        assert abs(np.mean(jitter)) < 4 * expect / math.sqrt(N)
    others = [j for j in range(5) if j not in cols and not (j == 0 and 2 in cols)]
    np.testing.assert_array_equal(y[:, others], copies[:, others])


def test_roughening_off_is_resampling_alone():
    """With the kernel off the step is the scheme's ancestors, the rows copied, and no other
    draw from the random stream."""
    x, w = correlated_cloud(4)
    for kernel in (ROUGHEN_OFF, ROUGHEN_GORDON):
        r1, r2 = np.random.default_rng(5), np.random.default_rng(5)
        y = x.copy()
        k = 0.0  # Gordon with K = 0 is off too
        idx = resample_and_roughen(y, w, np.array([1, 2]), 0, kernel, k, 1.0, -1, -1, 0.0, r1)
        ref = draw_ancestors(0, w, r2)
        np.testing.assert_array_equal(idx, ref)
        np.testing.assert_array_equal(y, x[ref])
        assert r1.bit_generator.state == r2.bit_generator.state


# Produced by the code before #22 (commit 32e39d2) on this script: the filters with roughening
# off must run as they did, bit for bit (forward and smoothed). Resampling, not roughening,
# decides these numbers, and a resampling flip moves them by far more than rounding.
BEFORE = {
    "pf": (13, 312.03647560167707, -1.704755737451592),
    "pf-sampled": (32, 313.38083495273736, 1.2692367768400796),
    "rbpf": (3, 312.06460761296535, -1.817389055415776),
}


@pytest.mark.parametrize("name", list(BEFORE))
def test_filters_without_roughening_run_as_before(name):
    from pfnav.config import SimulationConfig
    from pfnav.filters.particle import ParticleFilter, ParticleFilterSettings, run_filter
    from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
    from pfnav.models.along_track import AlongTrackModel
    from pfnav.sim.drive1d import simulate

    sim = simulate(SimulationConfig(duration_s=30.0), 4)
    pos = "sampled" if name == "pf-sampled" else "marginalised"
    st = ParticleFilterSettings(
        particles=40, seed=9, roughening=0.0, ess_threshold=0.9, position=pos
    )
    cls = RaoBlackwellisedParticleFilter if name == "rbpf" else ParticleFilter
    f = cls(AlongTrackModel(), st, smooth=True)
    r = run_filter(f, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d)
    m, _ = f.smoothed()
    n_res, fwd, smoothed = BEFORE[name]
    assert (int(r.resampled.sum()), float(r.mean[-1, 0])) == (n_res, fwd)
    # the smoother's backward sums move in their last digits with the libraries' versions
    # (numpy 2.4 against the 2.x this was recorded with: 1e-13 of the value); a resampling or
    # roughening change moves them by far more
    assert float(m[0, 0]) == pytest.approx(smoothed, rel=1e-11)


def test_the_rbpf_honours_the_roughening_setting():
    """The RBPF roughens S with the same step as the PF and the settings' kernel: Gordon,
    Liu–West and none give three different runs; and Liu–West with δ = 1 (no jitter, no
    shrinkage) is none."""
    from pfnav.config import SimulationConfig
    from pfnav.filters.particle import ParticleFilterSettings, run_filter
    from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
    from pfnav.models.along_track import AlongTrackModel
    from pfnav.sim.drive1d import simulate

    sim = simulate(SimulationConfig(duration_s=20.0), 1)
    out = {}
    for label, kw in {
        "off": {"roughening": 0.0},
        "gordon": {"roughening_preserve_variance": False},
        "liu-west": {},
        "delta-1": {"roughening_discount": 1.0},
    }.items():
        st = ParticleFilterSettings(particles=30, seed=2, resample="always", **kw)
        rb = RaoBlackwellisedParticleFilter(AlongTrackModel(), st)
        out[label] = run_filter(rb, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d).mean[:, 4]
    assert not np.array_equal(out["off"], out["gordon"])
    assert not np.array_equal(out["off"], out["liu-west"])
    assert not np.array_equal(out["gordon"], out["liu-west"])
    np.testing.assert_array_equal(out["delta-1"], out["off"])


def test_settings_map_to_the_kernel():
    from pfnav.filters.particle import ParticleFilterSettings

    assert ParticleFilterSettings(roughening=0.0).roughening_kernel() == (ROUGHEN_OFF, 1.0)
    gordon = ParticleFilterSettings(roughening_preserve_variance=False).roughening_kernel()
    assert gordon == (ROUGHEN_GORDON, 1.0)
    code, a = ParticleFilterSettings(roughening_discount=0.96).roughening_kernel()
    assert code == ROUGHEN_LIU_WEST and a == pytest.approx((3 * 0.96 - 1) / (2 * 0.96))
    with pytest.raises(ValueError, match="roughening_discount"):
        ParticleFilterSettings(roughening_discount=0.3)
