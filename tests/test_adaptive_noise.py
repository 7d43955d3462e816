"""The 3-D filters' noise scales learnt online (variational Bayes, Särkkä & Nummenmaa 2009:
:func:`pfnav.models.strapdown.vb_update`), the consistency monitor and the down-weighting of
a fix beyond the gate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import Outage
from pfnav.models.strapdown import (
    AD_ALPHA,
    AD_BETA,
    KIND_POS_H,
    KIND_VEL_H,
    N_AD,
    N_KINDS,
    N_THETA,
    TH_ADAPT_MAX,
    TH_ADAPT_PRIOR,
    TH_ADAPT_WINDOW,
    TH_GNSS_GATE,
    vb_update,
)
from pfnav.pipeline.consistency import consistency, gnss_sigma_factor, sigma_factor_text
from pfnav.pipeline.filtering import run_ins
from pfnav.pipeline.types import Fixes3D
from pfnav.sim.drive3d import simulate_drive_3d


def _theta(max_factor: float = 5.0, window_s: float = 60.0, prior: float = 3.0) -> np.ndarray:
    th = np.zeros(N_THETA)
    th[TH_ADAPT_MAX] = max_factor
    th[TH_ADAPT_WINDOW] = window_s
    th[TH_ADAPT_PRIOR] = prior
    th[TH_GNSS_GATE] = 30.0
    return th


def test_the_vb_data_term_has_the_noise_variance_as_its_expectation():
    # a random walk in 2-D seen directly with noise R, filtered by an exact Kalman filter
    # written here: the VB term (z − H x⁺)² + H P⁺ Hᵀ, the posterior residual plus what the
    # posterior does not know, averages R when R is right (R S⁻¹ R + H P⁺ Hᵀ = R for the
    # scalar rows in turn). 20 000 steps: the term's mean has a standard error of about
    # √(2/20 000) R ≈ 0.01 R (a χ²₁-like spread), so 0.04 R is four of them; the naive
    # posterior residual alone averages R S⁻¹ R, well below R (checked too)
    rng = np.random.default_rng(11)
    q, r = 0.3, 2.0
    x_true, x_hat, p = np.zeros(2), np.zeros(2), np.eye(2)
    terms, resid = [], []
    for _ in range(20_000):
        x_true = x_true + math.sqrt(q) * rng.standard_normal(2)
        p = p + q * np.eye(2)
        z = x_true + math.sqrt(r) * rng.standard_normal(2)
        for i in range(2):  # sequential scalar rows, as the kernel's
            s = p[i, i] + r
            k = p[:, i] / s
            x_hat = x_hat + k * (z[i] - x_hat[i])
            p = p - np.outer(k, p[i, :])
        for i in range(2):
            terms.append((z[i] - x_hat[i]) ** 2 + p[i, i])
            resid.append((z[i] - x_hat[i]) ** 2)
    assert abs(np.mean(terms) / r - 1.0) < 0.04, np.mean(terms) / r
    assert np.mean(resid) / r < 0.8  # without H P⁺ Hᵀ the estimate would be biased low


def test_vb_update_adds_that_term_and_half_a_dof_per_row():
    # one update of a 3-state error through the compiled helper against the same term
    # computed here from its own posterior: β grows by ½ Σ term / R_declared, α by ½ per row
    rng = np.random.default_rng(2)
    a = rng.normal(size=(3, 3))
    p0 = a @ a.T + np.eye(3)
    h = np.zeros((6, 3))
    h[0, 0] = h[1, 1] = 1.0
    dz = np.array([0.7, -0.4, np.nan, np.nan, np.nan, np.nan])
    r = np.array([0.5, 0.5, 1.0, 1.0, 1.0, 1.0])
    kinds = np.array([KIND_POS_H, KIND_POS_H, -1, -1, -1, -1])
    ad = np.zeros((N_KINDS, N_AD))
    th = _theta()
    p, x = p0.copy(), np.zeros(3)
    vb_update(p, x, h, dz, r, 1.0, np.arange(6), kinds, ad, 0.0, th, np.zeros((N_KINDS, 2)), 1.0)
    # the second iteration's update used λ̂ of the first; recompute it from p0 with that λ̂
    a0 = 3.0  # prior: three updates of two rows, α₀ = 3·2/2, β₀ = α₀
    lam = ad[KIND_POS_H, AD_BETA] / ad[KIND_POS_H, AD_ALPHA]
    assert ad[KIND_POS_H, AD_ALPHA] == pytest.approx(a0 + 1.0)

    # an exact joint update with R = λ̂₁ R_d, λ̂₁ from a first pass with λ = 1
    def post(lam_):
        rr = np.diag(r[:2] * lam_)
        hh = h[:2]
        s = hh @ p0 @ hh.T + rr
        k = p0 @ hh.T @ np.linalg.inv(s)
        xx = k @ dz[:2]
        pp = p0 - k @ hh @ p0
        return xx, pp

    def beta(xx, pp):
        e = dz[:2] - h[:2] @ xx
        return a0 + 0.5 * np.sum((e**2 + np.diag(h[:2] @ pp @ h[:2].T)) / r[:2])

    lam1 = beta(*post(1.0)) / (a0 + 1.0)
    xx, pp = post(lam1)
    np.testing.assert_allclose(x, xx, rtol=1e-9)
    np.testing.assert_allclose(p, pp, rtol=1e-9, atol=1e-12)
    assert ad[KIND_POS_H, AD_BETA] == pytest.approx(beta(xx, pp), rel=1e-9)
    assert lam == pytest.approx(beta(xx, pp) / (a0 + 1.0), rel=1e-9)


def _drive(seed: int = 3):
    cfg = PfnavConfig()
    sim = cfg.simulation3d.model_copy(
        update={"gnss_white_sigma_m": 1.0, "gnss_gm_sigma_m": 0.0, "duration_s": 240.0}
    )
    return cfg, simulate_drive_3d(sim, seed)


@pytest.fixture(scope="module")
def drive():
    return _drive()


def _run(cfg, d, declared_factor: float, outliers=None):
    llh = d.gnss_llh.copy()
    if outliers is not None:
        llh[outliers, 0] += 40.0 / 6.37e6  # 40 m north
    fixes = Fixes3D(
        d.gnss_t,
        llh,
        d.gnss_vel_ned,
        d.gnss_std_ned * declared_factor,
        np.full_like(d.gnss_llh, d.config.gnss_vel_sigma_mps),
    )
    # the filter told the simulator's truth but for the fixes' σ: its lever arm, white fix
    # errors (no Gauss–Markov share) and a clock it may trust (no widening of the fixes' σ by
    # the speed times the IMU clock's uncertainty), so the rows' σ is the declared one
    upd = {
        "lever_arm_frd_m": list(d.config.lever_arm_frd_m),
        "gnss_gm_sigma_m": 0.0,
        "time_offset_sigma_s": 1e-6,
    }
    c = cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=upd)})
    return run_ins(c, d.imu_t, d.w_imu, d.f_imu, fixes, "ekf", [Outage(150.0, 15.0)])


@pytest.mark.parametrize("declared", [3.0, 1.0 / 3.0])
def test_the_fixes_sigma_factor_converges_to_the_true_one(drive, declared):
    # the fixes' declared σ three times too large (pessimistic) and three times too small
    # (optimistic): the learnt factor √λ̂ on the declared σ must find 1/3 and 3. The
    # simulated errors are white (1 m per axis) so the VB's model holds; a minute of 4 Hz
    # fixes (480 horizontal rows) estimates λ with a relative spread of about √(2/480) ≈ 6 %,
    # 3 % in σ: the median over the last 3 minutes within 15 % of the truth allows the
    # closed loop's own small bias (the IMU's noise is estimated from the log) and that spread
    cfg, d = drive
    sol = _run(cfg, d, declared)
    late = sol.t > sol.t[0] + 60.0
    got = np.median(sol.sigma_factor[late, KIND_POS_H])
    assert abs(got * declared - 1.0) < 0.15, (declared, got)
    # the velocities' declared σ is the simulator's own: their factor stays near 1
    v = np.median(sol.sigma_factor[late, KIND_VEL_H])
    assert 0.8 < v < 1.25, v
    f = gnss_sigma_factor(sol)
    text = sigma_factor_text(f)
    assert ("pessimistic" if declared > 1 else "optimistic") in text, text


def test_the_sigma_factor_is_bounded(drive):
    # declared 20× too large: the truth (1/20) lies beyond the bound; the factor stops at 1/5
    cfg, d = drive
    sol = _run(cfg, d, 20.0)
    sf = sol.sigma_factor[:, KIND_POS_H]
    assert sf.min() >= 0.2 - 1e-12
    assert np.median(sf[sol.t > sol.t[0] + 60.0]) == pytest.approx(0.2, abs=0.01)


def test_a_fix_beyond_the_gate_is_down_weighted_and_counted(drive):
    # six isolated 40 m jumps: each is taken with its R inflated until its NIS meets the
    # gate (counted, not dropped) and moves the estimate by far less than the jump
    cfg, d = drive
    bad = np.array([300, 400, 500, 700, 800, 900])  # 600-660: the outage
    clean = _run(cfg, d, 1.0)
    sol = _run(cfg, d, 1.0, outliers=bad)
    assert clean.counts["gnss_downweighted"] == 0
    assert sol.counts["gnss_downweighted"] == bad.size, sol.counts
    # the fused track moves by little where the jumps were (a 40 m fix at the gate's weight)
    d_n = (sol.llh[:, 0] - clean.llh[:, 0]) * 6.37e6
    assert np.abs(d_n).max() < 2.0, np.abs(d_n).max()
    c = consistency(sol, sol.counts["gnss_downweighted"])
    assert c["gnss_pos_h"]["downweighted"] == bad.size


def test_the_consistency_section_names_every_kind_it_saw(drive):
    cfg, d = drive
    sol = _run(cfg, d, 1.0)
    c = consistency(sol, 0)
    for kind in ("gnss_pos_h", "gnss_pos_v", "gnss_vel_h", "gnss_vel_v", "nhc"):
        e = c[kind]
        assert e["updates"] > 100
        assert 0.0 <= e["windows_outside_chi2_95"] <= 1.0
        # within the declared bounds: σ factor in [1/5, 5], NHC and ZUPT never below 1
        # (their σ is a physical floor)
        lo = 1.0 if kind in ("nhc", "zupt") else 1.0 / 5.0
        assert lo - 1e-9 <= e["sigma_factor_min"] and e["sigma_factor_max"] <= 5.0 + 1e-9, e
    # the declared σ right: the fixes' NIS per dof near 1 (it is the χ² mean)
    assert 0.7 < c["gnss_pos_h"]["nis_per_dof"] < 1.4, c["gnss_pos_h"]


def test_the_gauss_markov_share_of_the_fixes_sigma_is_calibrated_too(drive):
    # #23's u-blox: a receiver whose declared σ is three times its error, all of it white.
    # Before, the declared 3 m less the 0.96 m of jitter the fixes show stayed a 2.84 m
    # Gauss–Markov wander the receiver does not have (factor on the reported 0.99, truth
    # 0.33: slow error and INS drift are one direction the innovations hardly separate). The
    # positions against the receiver's velocities bound the wander instead
    # (pfnav.sensors.noise.fix_slow_sigma: its bound on a zero wander under 1 m of jitter,
    # 0.62 m measured), the white rows take the rest of the budget and the VB scales them to
    # the jitter (the white case's spread, 3 % in σ; 10 %)
    cfg, d = drive
    fixes = Fixes3D(
        d.gnss_t,
        d.gnss_llh,
        d.gnss_vel_ned,
        d.gnss_std_ned * 3.0,
        np.full_like(d.gnss_llh, d.config.gnss_vel_sigma_mps),
    )
    upd = {
        "lever_arm_frd_m": list(d.config.lever_arm_frd_m),
        "gnss_gm_sigma_m": 3.0,
        "time_offset_sigma_s": 1e-6,
    }
    c = cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=upd)})
    sol = run_ins(c, d.imu_t, d.w_imu, d.f_imu, fixes, "ekf", [Outage(150.0, 15.0)])
    f = gnss_sigma_factor(sol)
    rep = f["on_reported"]
    assert rep["gm_m"] < 0.8, rep  # the wander's bound, not the budget's 2.84 m
    white = rep["white_median_m"] * f["position_h"]["median"]
    assert white == pytest.approx(1.0, rel=0.1), f
    # the whole factor on the reported: the white's third with the bound's wander (√(0.62²
    # + 1.05²)/3 = 0.41 measured, truth 0.33; it was 0.99)
    assert 0.28 < rep["median"] < 0.5, rep
    assert "pessimistic" in sigma_factor_text(f)
