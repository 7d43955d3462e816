"""The 3-D error-state model and the strapdown filters: linearisation against finite
differences of the nominal equations, the sequential update against the batch Kalman update,
and the EKF / RBPF on simulated 3-D drives with outages, ZUPT and the non-holonomic constraint."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from pfnav.config import PfnavConfig, load_config
from pfnav.evaluate.outages import Outage
from pfnav.models.strapdown import (
    ATT,
    N_AUX,
    StrapdownModel,
    apply_correction,
    corrected_imu,
    error_transition,
    gnss_rows,
    ned_difference,
    nhc_rows,
    propagate_with,
    repair_covariance,
    scalar_update,
    variance_floor,
)
from pfnav.nav.mechanization import mechanize_step, q_from_euler, q_mul, q_to_dcm
from pfnav.pipeline.filtering import run_ins
from pfnav.pipeline.score import (
    horizontal_error,
    horizontal_error_ne,
    inside_95_h,
    score_outages,
)
from pfnav.pipeline.types import Fixes3D
from pfnav.sim.drive3d import run_overrides, simulate_drive_3d

LLH0 = np.array([math.radians(40.1), math.radians(-105.1), 1600.0])
# a loosely coupled model's parameters: apply_correction reads the layout (no clock) from them
THETA0 = StrapdownModel().theta()


def _corrupt(x, q, vel, llh, ba, bg):
    """The estimate that carries error x (estimate − truth) about a true nominal (its time
    offset, when x has one, is left to the caller)."""
    qe, ve, pe, bae, bge = q.copy(), vel.copy(), llh.copy(), ba.copy(), bg.copy()
    # apply_correction removes an error; removing −x adds it
    apply_correction(
        -x.copy(), qe, ve, pe, bae, bge, np.zeros(3), np.zeros(3), np.zeros(N_AUX), THETA0
    )
    return qe, ve, pe, bae, bge


@pytest.mark.parametrize("n", [15, 21])
def test_error_dynamics_match_finite_differences_of_the_mechanization(n):
    # a true nominal and an estimate carrying a small error x0 (estimate − truth), each
    # stepped 10 ms by the mechanization with its own sensor-error corrections: the change
    # of the error must be Φ x0 − x0 to the step's second order
    rng = np.random.default_rng(1)
    theta = StrapdownModel(scale_factors=n == 21).theta()
    q = q_from_euler(0.05, -0.04, 1.1)
    vel = np.array([9.0, -4.0, 0.3])
    llh = LLH0.copy()
    ba, bg = np.array([0.05, -0.02, 0.03]), np.radians([0.3, -0.2, 0.5])
    sa = np.array([0.01, -0.02, 0.015]) if n == 21 else np.zeros(3)
    sg = np.array([0.02, 0.01, -0.01]) if n == 21 else np.zeros(3)
    w_raw = (1 + sg) * np.array([0.02, -0.03, 0.25]) + bg
    f_raw = (1 + sa) * np.array([1.2, 2.0, -9.7]) + ba
    dt = 0.01
    sig = [1.0] * 3 + [0.1] * 3 + [2e-3] * 3 + [0.01] * 3 + [1e-3] * 3 + [5e-3] * 6
    x0 = rng.normal(0.0, sig[:n])
    truth = (q, vel, llh, ba, bg, sa, sg)
    est = [a.copy() for a in truth]
    apply_correction(-x0.copy(), *est, np.zeros(N_AUX), THETA0)  # removing −x0 adds the error x0

    def step(state):
        qq, vv, pp, b_a, b_g, s_a, s_g = (a.copy() for a in state)
        wc, fc = corrected_imu(w_raw, f_raw, b_g, b_a, s_g, s_a, n)
        mechanize_step(qq, vv, pp, wc * dt, fc * dt, np.zeros(3), np.zeros(3), dt)
        return qq, vv, pp, b_a, b_g, s_a, s_g

    def error(e, t):
        dq = q_mul(t[0], np.array([e[0][0], -e[0][1], -e[0][2], -e[0][3]]))  # true ⊗ est*
        parts = [ned_difference(e[2], t[2]), e[1] - t[1], 2.0 * dq[1:] * np.sign(dq[0])]
        parts += [e[3] - t[3], e[4] - t[4]] + ([e[5] - t[5], e[6] - t[6]] if n == 21 else [])
        return np.concatenate(parts)

    x1 = error(step(est), step(truth))
    wc, fc = corrected_imu(w_raw, f_raw, bg, ba, sg, sa, n)
    phi, _ = error_transition(n, q, vel, llh, wc, fc, dt, theta)
    change_true = x1 - x0
    change_model = phi @ x0 - x0
    big = np.abs(change_true) > 1e-3 * np.abs(change_true).max()
    rel = np.abs(change_model - change_true)[big] / np.abs(change_true)[big]
    np.testing.assert_array_less(rel, 0.05)


@pytest.mark.parametrize("which", ["velocity", "position"])
def test_transport_rate_couplings_match_the_mechanization(which):
    # the couplings through the frame rates (~v/R, 3e-6 rad/s at 20 m/s), too small for the
    # test above to see beside the large terms: an error in velocity (1 m/s per axis) or in
    # position (100 m per axis) alone, stepped 10 ms by the mechanization. The attitude
    # error it makes (δω_in: the estimate's frame turns at the estimate's rate) and the
    # velocity and position errors' own couplings must be Φ's, each to 2 %
    theta = StrapdownModel().theta()
    q = q_from_euler(0.05, -0.04, 1.1)
    vel = np.array([15.0, -12.0, 0.8])
    llh = LLH0.copy()
    w_raw = np.array([0.02, -0.03, 0.25])
    f_raw = np.array([1.2, 2.0, -9.7])
    dt = 0.01
    x0 = np.zeros(15)
    if which == "velocity":
        x0[3:6] = [1.0, -1.0, 0.5]
    else:
        x0[0:3] = [100.0, -100.0, 50.0]
    z3 = np.zeros(3)
    truth = (q, vel, llh, z3, z3, z3, z3)
    est = [a.copy() for a in truth]
    apply_correction(-x0.copy(), *est, np.zeros(N_AUX), THETA0)

    def step(state):
        qq, vv, pp = (a.copy() for a in state[:3])
        mechanize_step(qq, vv, pp, w_raw * dt, f_raw * dt, z3, z3, dt)
        return qq, vv, pp

    def error(e, t):
        (qe, ve, pe), (qt, vt, pt) = e, t
        dq = q_mul(qt, np.array([qe[0], -qe[1], -qe[2], -qe[3]]))
        return np.concatenate([ned_difference(pe, pt), ve - vt, 2.0 * dq[1:] * np.sign(dq[0])])

    # the error as the metric measures it at the start (the east metres of a longitude
    # differ by tan L·δL between the two latitudes), then after the step
    x0[:9] = error(est[:3], truth[:3])
    x1 = error(step(est), step(truth))
    phi, _ = error_transition(15, q, vel, llh, w_raw, f_raw, dt, theta)
    model = (phi @ x0)[:9]
    # the reduced Φ (no frame-rate couplings) is what the test must tell apart: its
    # attitude change is zero here, and the true one is not
    rows = slice(6, 9)
    assert np.abs(x1[rows]).max() > 1e-12
    np.testing.assert_allclose(model[rows], x1[rows], rtol=0.02, atol=0.02 * np.abs(x1[rows]).max())
    # the north and east position rows and the velocity rows (the down position's change here
    # is the trapezoid's dt² share of the gravity gradient, which Φ = I + F dt leaves out)
    r = [0, 1, 3, 4, 5]
    change, want = (model - x0[:9])[r], (x1 - x0[:9])[r]
    np.testing.assert_allclose(change, want, rtol=0.02, atol=1e-3 * np.abs(want).max())


@pytest.mark.parametrize("n", [15, 16, 19])
def test_measurement_rows_match_finite_differences(n):
    # 16: with the IMU time offset (and a carried sensor's vertical row at the sensor, its
    # sideways row's point behind it); 19: with the GNSS Gauss-Markov error and the offset
    model = StrapdownModel(
        time_offset=n in (16, 19),
        gnss_gm_sigma_m=2.0 if n == 19 else 0.0,
        lever_arm_frd_m=(0.4, -0.2, -1.1),
        nhc_lever_arm_frd_m=(-1.5, 0.1, 0.8),
        nhc_vertical_lever_frd_m=(0.0, 0.0, 0.0) if n == 16 else None,
    )
    theta = model.theta()
    q = q_from_euler(0.1, -0.05, 2.0)
    vel = np.array([6.0, 7.0, -0.2])
    llh = LLH0.copy()
    w_b = np.array([0.05, -0.02, 0.3])
    fix_llh = llh + np.array([1e-6, -2e-6, 0.5])
    fix_vel = np.array([6.1, 6.8, 0.0])
    lag = 0.013
    aux = np.array([0.4, -0.7, 1.1, -0.1])  # GNSS error estimate (NED m), time offset (s)
    assert model.n_states == n
    acc = np.array([0.8, -1.5, 0.1])  # the nominal's acceleration a lag ago, NED m/s²
    h0, dz0 = gnss_rows(q, vel, llh, w_b, fix_llh, fix_vel, lag, n, theta, aux, np.zeros(3), acc)
    hn0, dzn0, _ = nhc_rows(q, vel, w_b, n, theta)
    if n == 16:  # the vertical row at the sensor: its body-z velocity, no ω × l
        assert dzn0[1] == pytest.approx(q_to_dcm(q)[:, 2] @ vel, abs=1e-12)
        assert not hn0[1, 12:15].any()
    # steps large enough that latitude in radians keeps its digits, small enough to be linear
    steps = np.array([1e-2] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-6] * 3)
    steps = np.concatenate([steps, [1e-2] * 3 if n == 19 else [], [1e-4]])
    for j in range(n):
        x = np.zeros(n)
        eps = steps[j]
        x[j] = eps
        qe, ve, pe, bae, bge = _corrupt(x, q, vel, llh, np.zeros(3), np.zeros(3))
        aux_e = aux.copy()  # the estimate's extras carry their errors
        if j >= 15:
            aux_e[3 if j == n - 1 else j - 15] += eps
        # the rate the estimate sees: ω − δb_g
        h1, dz1 = gnss_rows(
            qe, ve, pe, w_b - x[12:15], fix_llh, fix_vel, lag, n, theta, aux_e, np.zeros(3), acc
        )
        np.testing.assert_allclose((dz1 - dz0) / eps, h0[:, j], atol=2e-4, err_msg=f"GNSS col {j}")
        hn1, dzn1, _ = nhc_rows(qe, ve, w_b - x[12:15], n, theta)
        np.testing.assert_allclose(
            (dzn1 - dzn0) / eps, hn0[:, j], atol=2e-4, err_msg=f"NHC col {j}"
        )


def test_sequential_scalar_updates_equal_the_batch_kalman_update():
    rng = np.random.default_rng(7)
    a = rng.normal(size=(15, 15))
    p = a @ a.T + 15 * np.eye(15)
    hm = rng.normal(size=(6, 15))
    r = rng.uniform(0.5, 2.0, 6)
    dz = rng.normal(size=6)
    # batch: K = P Hᵀ (H P Hᵀ + R)⁻¹, x = K dz, P⁺ = (I − K H) P
    s = hm @ p @ hm.T + np.diag(r)
    k = p @ hm.T @ np.linalg.inv(s)
    x_batch = k @ dz
    p_batch = (np.eye(15) - k @ hm) @ p
    x = np.zeros(15)
    pp = p.copy()
    ll = 0.0
    for m in range(6):
        nu, sv = scalar_update(pp, x, hm[m], dz[m], r[m])
        ll += -0.5 * (nu * nu / sv + math.log(2 * math.pi * sv))
    np.testing.assert_allclose(x, x_batch, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pp, p_batch, rtol=1e-9, atol=1e-10)
    # and the summed log-likelihood is the joint Gaussian's
    ll_joint = -0.5 * (dz @ np.linalg.solve(s, dz) + np.linalg.slogdet(2 * math.pi * s)[1])
    assert abs(ll - ll_joint) < 1e-9


def _exact(m) -> list:
    return [[Fraction(float(v)) for v in row] for row in np.atleast_2d(m)]


def _exact_update(p: np.ndarray, h: np.ndarray, r: float) -> np.ndarray:
    """P − P h hᵀ P / (hᵀPh + r) in exact rational arithmetic from the float64 inputs (every
    form of the update is this one in exact arithmetic), rounded once at the end."""
    n = h.size
    pe, he, re = _exact(p), [Fraction(float(v)) for v in h], Fraction(float(r))
    ph = [sum(pe[i][j] * he[j] for j in range(n)) for i in range(n)]
    s = re + sum(he[i] * ph[i] for i in range(n))
    return np.array([[float(pe[i][j] - ph[i] * ph[j] / s) for j in range(n)] for i in range(n)])


def _exactly_positive_definite(p: np.ndarray) -> bool:
    """Gaussian elimination in rationals: every pivot of the float64 matrix as stored > 0."""
    a = _exact(p)
    n = len(a)
    for k in range(n):
        if a[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            for j in range(k + 1, n):
                a[i][j] -= f * a[k][j]
    return True


def _ill_conditioned(rng, n=21) -> np.ndarray:
    # eigenvalues 1e-12 ... 1e4: a fresh filter's metres beside a settled attitude's µrad²
    u, _ = np.linalg.qr(rng.normal(size=(n, n)))
    p = u @ np.diag(np.logspace(-12, 4, n)) @ u.T
    return 0.5 * (p + p.T)


def test_scalar_update_equals_the_exact_update_on_an_ill_conditioned_p():
    # against the update in exact rational arithmetic, to a few rounding units of ‖P‖
    # (eps·‖P‖ = 2e-12 here: below every eigenvalue but the smallest, so a wrong gain, a
    # dropped term or a half-done mirror fails it), for r from 1 down to 1e-12
    rng = np.random.default_rng(11)
    p = _ill_conditioned(rng)
    assert _exactly_positive_definite(p)
    tol = 4.0 * np.finfo(float).eps * np.abs(p).max()
    for r in (1.0, 1e-4, 1e-8, 1e-10, 1e-12):
        h = rng.normal(size=21)
        h[rng.uniform(size=21) < 0.5] = 0.0  # rows are sparse, and the kernel skips zeros
        x = np.zeros(21)
        pp = p.copy()
        nu, s = scalar_update(pp, x, h, 0.7, r)
        assert np.array_equal(pp, pp.T)
        ref = _exact_update(p, h, r)
        np.testing.assert_array_less(np.abs(pp - ref), tol, err_msg=f"r = {r}")
        assert s == pytest.approx(h @ p @ h + r, rel=1e-12)
        np.testing.assert_allclose(x, p @ h / s * 0.7, rtol=0, atol=1e-12 * np.abs(x).max())
        assert _exactly_positive_definite(pp), r
    # the same check catches a plausible slip: the gain's denominator without r
    pp = p.copy()
    h = rng.normal(size=21)
    ph = p @ h
    slip = p - np.outer(ph, ph) / (h @ ph)
    assert np.abs(slip - _exact_update(pp, h, 1e-8)).max() > tol


def test_covariance_stays_symmetric_positive_definite_over_thousands_of_tiny_r_updates():
    # 3000 updates with r of 1e-14 ... 1e-8 (far below hᵀPh ~ 1e4) between propagations, on
    # an ill-conditioned P: exactly symmetric after every one, positive definite (float
    # Cholesky after every one; exact rational pivots every 300)
    rng = np.random.default_rng(2)
    n = 21
    p = _ill_conditioned(rng, n)
    phi = np.eye(n) + 0.01 * rng.normal(size=(n, n)) * (rng.uniform(size=(n, n)) < 0.1)
    x = np.zeros(n)
    for it in range(3000):
        h = np.zeros(n)
        if it % 3 == 0:
            h[rng.integers(n)] = 1.0
        else:
            mask = rng.uniform(size=n) < 0.3
            h[mask] = rng.normal(size=int(mask.sum()))
        if not h.any():
            continue
        scalar_update(p, x, h, 0.0, 10.0 ** rng.uniform(-14, -8))
        if it % 10 == 9:
            propagate_with(p, phi, np.full(n, 1e-14))
        assert np.array_equal(p, p.T), it
        np.linalg.cholesky(p)
        if it % 300 == 299:
            assert _exactly_positive_definite(p), it


def test_a_covariance_made_indefinite_is_raised_to_its_floor_never_zeroed():
    # the repair the kernel applies after each propagation: a P that is fine is left alone;
    # one rounding has made indefinite (a negative variance, or a combination below zero) is
    # rebuilt with every direction at least its floor — no state becomes "perfectly known"
    model = StrapdownModel(gnss_gm_sigma_m=2.0, time_offset=True)
    n, theta = model.n_states, model.theta()
    floor = variance_floor(n, theta)
    assert np.all(floor > 0)
    rng = np.random.default_rng(4)
    a = rng.normal(size=(n, n))
    good = a @ a.T * 1e-2 + np.diag(floor * 10)
    p = good.copy()
    assert repair_covariance(p, floor, np.zeros((n, n))) == 0
    assert np.array_equal(p, good)
    # a negative variance (rounding's, of a nearly decoupled state): raised to its floor's
    # level, and the rest of P left as it was
    bad = good.copy()
    bad[ATT + 2, :] *= 1e-9
    bad[:, ATT + 2] *= 1e-9
    bad[ATT + 2, ATT + 2] = -1e-12
    p = bad.copy()
    assert repair_covariance(p, floor, np.zeros((n, n))) == 1
    assert floor[ATT + 2] <= p[ATT + 2, ATT + 2] < 3.0 * floor[ATT + 2]
    keep = [i for i in range(n) if i != ATT + 2]
    np.testing.assert_allclose(p[np.ix_(keep, keep)], bad[np.ix_(keep, keep)], rtol=1e-9)
    # a pair whose correlation passed 1 (a combination with negative variance): every
    # direction of the rebuilt P at least twice the floor, and it passes the test again
    bad = good.copy()
    bad[0, 1] = bad[1, 0] = 1.01 * math.sqrt(bad[0, 0] * bad[1, 1])
    p = bad.copy()
    assert repair_covariance(p, floor, np.zeros((n, n))) == 1
    assert np.array_equal(p, p.T)
    lam = np.linalg.eigvalsh(p / np.sqrt(np.outer(floor, floor)))
    assert lam.min() > 1.99
    assert repair_covariance(p.copy(), floor, np.zeros((n, n))) == 0
    assert np.all(np.diag(p) >= floor)


def test_the_prior_covariance_is_positive_definite_whatever_sigma_the_first_fix_reports():
    # an RTK fix reports 2 cm, under the GNSS Gauss–Markov error's 5 cm vertically (1.5 × the
    # capped sigma): the position block [[σ², −e²], [−e², e²]] had been indefinite there, so
    # the repair fired on the prior of every real run (a review found it); the first fix's
    # error is e plus a white rest, never less than e
    from pfnav.config import StrapdownConfig
    from pfnav.pipeline.start_strapdown import initial_covariance

    for time_offset, scale in ((False, False), (True, True)):
        c = StrapdownConfig()
        model = StrapdownModel(
            gnss_gm_sigma_m=c.gnss_gm_sigma_m, time_offset=time_offset, scale_factors=scale
        )
        floor = variance_floor(model.n_states, model.theta())
        for sd in ([0.01, 0.01, 0.02], [2.0, 2.0, 3.0], [0.002, 0.002, 0.004]):
            p0, gm = initial_covariance(c, model, np.array(sd), np.zeros(3), 5.0, 0.5)
            np.linalg.cholesky(p0)
            assert repair_covariance(p0.copy(), floor, np.zeros_like(p0)) == 0, sd
            assert np.all(np.diag(p0)[:3] >= gm**2)


def test_joint_innovation_likelihood_is_the_gaussians():
    # the RBPF weighs a gated fix by this and an accepted one by the sequential updates' sum:
    # both must be log N(dz; 0, H P Hᵀ + R), checked against scipy
    from scipy.stats import multivariate_normal

    from pfnav.filters.ins import _nis

    rng = np.random.default_rng(5)
    a = rng.normal(size=(15, 15))
    p = a @ a.T + np.eye(15)
    hm = rng.normal(size=(6, 15))
    r = rng.uniform(0.5, 2.0, 6)
    dz = rng.normal(size=6)
    for rows in ((0, 1, 2), (0, 1, 2, 3, 4, 5)):
        idx = list(rows)
        s = hm[idx] @ p @ hm[idx].T + np.diag(r[idx])
        nis, ll = _nis(p, hm, dz, r, rows)
        assert nis == pytest.approx(dz[idx] @ np.linalg.solve(s, dz[idx]), rel=1e-10)
        assert ll == pytest.approx(multivariate_normal(np.zeros(len(idx)), s).logpdf(dz[idx]))


def test_a_navigator_that_turns_non_finite_stops_the_run_with_its_time(drives):
    from pfnav.filters.particle import FilterDegeneracyError

    d = drives[1]
    f = d.f_imu.copy()
    k = int(np.searchsorted(d.imu_t, 150.0))
    f[k] = np.inf  # a sample no reader would pass, straight into the kernel
    for method in ("ekf", "rbpf"):
        with pytest.raises(FilterDegeneracyError, match=rf"t = {d.imu_t[k]:.3f} s"):
            run_ins(_cfg(), d.imu_t, d.w_imu, f, _fixes(d), method, particles=4)


def _fixes(d) -> Fixes3D:
    return Fixes3D(
        d.gnss_t,
        d.gnss_llh,
        d.gnss_vel_ned,
        d.gnss_std_ned,
        np.full_like(d.gnss_llh, d.config.gnss_vel_sigma_mps),
    )


def _cfg(**strapdown) -> PfnavConfig:
    # the simulated drives' lever arm, given as a user gives a log's
    cfg = load_config(None, run_overrides(PfnavConfig().simulation3d))
    return cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=strapdown)})


def _drift(cfg, d, method, outages, **kw):
    sol = run_ins(cfg, d.imu_t, d.w_imu, d.f_imu, _fixes(d), method, outages, **kw)
    err = horizontal_error(sol, d.truth["t"], d.truth["llh"])
    return sol, err, score_outages(sol, err, outages, float(d.gnss_t[0]))


SEEDS = (1, 2, 4, 5, 6, 7)


@pytest.fixture(scope="module")
def drives():
    cfg = PfnavConfig()
    return {s: simulate_drive_3d(cfg.simulation3d, s) for s in SEEDS}


def test_ekf_tracks_the_simulated_drive_and_its_sigmas_are_honest(drives):
    cfg = _cfg()
    out = [Outage(120.0, 20.0)]
    for s in SEEDS:
        sol, err, _ = _drift(cfg, drives[s], "ekf", out)
        ok = (sol.t > sol.info["start_s"] + 10) & ((sol.t < 120) | (sol.t > 150))
        # with GNSS: metre-level (the fixes carry 2 m of Gauss-Markov error)
        assert np.sqrt(np.mean(err[ok] ** 2)) < 4.0, s
    # consistency where the model is right: the simulated fixes' error is white plus a
    # Gauss-Markov part, which the default model carries as a state. The share of samples
    # inside the filter's own 95 % ellipse (eᵀP⁻¹e ≤ 5.991 of the north-east covariance) must
    # be ≥ 0.9 in the median over drives (measured 1.0, 0.95, 0.89, 1.0: an error that
    # wanders for tens of seconds makes one drive's share lumpy); the same filter taking the
    # fixes as white is over-confident (measured 0.06-0.22)
    inside, inside_white = [], []
    white = _cfg(gnss_gm_sigma_m=0.0)
    for s in SEEDS[:4]:
        d = drives[s]
        for c, store in ((white, inside_white), (cfg, inside)):
            sol, _, _ = _drift(c, d, "ekf", out)
            ok = sol.t > sol.info["start_s"] + 10
            ne = horizontal_error_ne(sol, d.truth["t"], d.truth["llh"])
            var_n, var_e = sol.std[:, 0] ** 2, sol.std[:, 1] ** 2
            store.append(np.mean(inside_95_h(ne[:, 0], ne[:, 1], var_n, var_e, sol.cov_ne)[ok]))
            # the covariance is a covariance: |ρ_NE| ≤ 1
            assert np.all(sol.cov_ne**2 <= var_n * var_e * (1 + 1e-9))
    assert np.median(inside) > 0.9, inside
    assert np.median(inside_white) < 0.5, inside_white


def test_nhc_and_zupt_each_reduce_outage_drift(drives):
    out = [Outage(120.0, 20.0)]
    with_nhc = [_drift(_cfg(), drives[s], "ekf", out)[2][0]["drift_m"] for s in SEEDS]
    no_nhc = [_drift(_cfg(nhc=False), drives[s], "ekf", out)[2][0]["drift_m"] for s in SEEDS]
    assert np.median(with_nhc) < 0.7 * np.median(no_nhc)
    # an outage over the mid-drive stop: ZUPT/ZARU pin the velocity while it stands
    with_z, no_z = [], []
    for s in SEEDS:
        d = drives[s]
        v = d.truth["speed"]
        t = d.truth["t"]
        stopped = np.nonzero((v < 1e-3) & (t > 40) & (t < d.config.duration_s - 30))[0]
        t_stop = float(t[stopped[0]])
        o = [Outage(t_stop - 5.0 - float(d.gnss_t[0]), 25.0)]
        with_z.append(_drift(_cfg(), d, "ekf", o)[2][0]["drift_m"])
        no_z.append(_drift(_cfg(zupt=False), d, "ekf", o)[2][0]["drift_m"])
    assert np.median(with_z) < 0.5 * np.median(no_z)


def test_rbpf_weights_are_each_navigators_innovation_likelihood():
    # one IMU step and one fix through the compiled bank, against the weights computed here:
    # each navigator mechanized and its covariance propagated with the model's own
    # functions, then log N(δz; 0, H P Hᵀ + R) of the fix from scipy
    from scipy.stats import multivariate_normal

    from pfnav.filters.ins import (
        OPT_ESS,
        OPT_NHC,
        OPT_ZUPT,
        ins_bank_run,
        kernel_carry,
        line_records,
        raw_records,
        smoother_records,
    )
    from pfnav.models.strapdown import N_AD, N_KINDS, propagate_covariance
    from pfnav.pipeline.start_strapdown import kernel_options

    cfg = PfnavConfig()
    c = cfg.strapdown
    model = StrapdownModel.from_config(c)
    theta, n, n_p = model.theta(), model.n_states, 3
    t = np.array([0.0, 0.01])
    f_raw = np.tile([0.3, -0.1, -9.79], (2, 1))
    w_raw = np.tile([0.001, -0.002, 0.05], (2, 1))
    yaws = np.radians([10.0, 14.0, 30.0])
    q0 = np.array([q_from_euler(0.01, -0.02, y) for y in yaws])
    vel0 = np.array([[5.0 * math.cos(y), 5.0 * math.sin(y), 0.0] for y in yaws])
    llh0 = np.tile(LLH0, (n_p, 1))
    rng = np.random.default_rng(3)
    a = rng.normal(size=(n, n))
    p0 = np.tile(0.01 * (a @ a.T) + 0.01 * np.eye(n), (n_p, 1, 1))
    fix_llh = (LLH0 + [3e-7, -2e-7, 0.4])[None, :]
    fix_vel = np.array([[4.8, 1.2, 0.05]])
    std, vstd = np.full((1, 3), 0.5), np.full((1, 3), 0.1)
    opts = kernel_options(cfg, c, t)
    opts[OPT_NHC] = opts[OPT_ZUPT] = 0.0
    opts[OPT_ESS] = 0.0  # no resampling: the weights are the likelihoods
    state = [
        q0.copy(), vel0.copy(), llh0.copy(), np.zeros((n_p, 3)), np.zeros((n_p, 3)),
        np.zeros((n_p, 3)), np.zeros((n_p, 3)), np.zeros((n_p, N_AUX)),
        np.zeros((n_p, N_KINDS, N_AD)), p0.copy(),
    ]  # fmt: skip
    logw = np.full(n_p, -math.log(n_p))
    ins_bank_run(
        t, w_raw, f_raw, np.zeros(2, np.bool_), t[1:], fix_llh, fix_vel, std, vstd,
        np.ones(1, np.bool_), *state, logw, theta, opts, 0, np.random.default_rng(0),
        *smoother_records(0, n), line_records(), raw_records(), np.zeros(1, np.int64),
        kernel_carry(n_p, 0, 0.01, theta, raw_records()), t.size, t.size - 1,
    )  # fmt: skip
    expected = []
    for i in range(n_p):
        q, vel, llh, pp = q0[i].copy(), vel0[i].copy(), llh0[i].copy(), p0[i].copy()
        dt = t[1] - t[0]
        mechanize_step(q, vel, llh, w_raw[1] * dt, f_raw[1] * dt, 0 * w_raw[0], 0 * f_raw[0], dt)
        propagate_covariance(pp, q, vel, llh, w_raw[1], f_raw[1], dt, theta)
        hm, dz = gnss_rows(
            q, vel, llh, w_raw[1], fix_llh[0], fix_vel[0], 0.0, n, theta, np.zeros(4),
            np.zeros(3), np.zeros(3),
        )  # fmt: skip
        s = hm @ pp @ hm.T + np.diag(np.concatenate([std[0] ** 2, vstd[0] ** 2]))
        expected.append(multivariate_normal(np.zeros(6), s).logpdf(dz))
    expected = np.array(expected)
    # up to the normalisation: the differences between navigators
    np.testing.assert_allclose(logw - logw[0], expected - expected[0], rtol=1e-8, atol=1e-8)
    assert abs(expected[2] - expected[0]) > 1.0  # the test distinguishes the hypotheses


def test_the_ekf_bank_with_one_navigator_is_the_ekf_and_with_40_within_a_centimetre(drives):
    d = drives[1]
    out = [Outage(120.0, 20.0)]
    cfg = _cfg()
    ekf, err_e, m_e = _drift(cfg, d, "ekf", out)
    one, err_1, m_1 = _drift(cfg, d, "rbpf", out, particles=1)
    np.testing.assert_array_equal(one.llh, ekf.llh)
    # once the fixes' velocities pin the heading the bank's navigators collapse onto the
    # EKF's answer (one resampling here): the CHANGELOG's "within 0.01 m" of RMSE and drift.
    # Measured on drives 1, 2, 4 with seeds 3, 4: RMSE and drift within 1.4 mm of the EKF's,
    # the error at any instant within 3.2 mm
    many, err_m, m_m = _drift(cfg, d, "rbpf", out, particles=40, seed=3)
    assert many.counts["resamplings"] >= 1  # the bank did resample (and jitter)
    ok = many.t > many.info["start_s"] + 10
    rms_m, rms_e = (np.sqrt(np.mean(e[ok] ** 2)) for e in (err_m, err_e))
    assert abs(rms_m - rms_e) < 0.01, (rms_m, rms_e)
    assert abs(m_m[0]["drift_m"] - m_e[0]["drift_m"]) < 0.01, (m_m, m_e)
    assert np.abs(err_m[ok] - err_e[ok]).max() < 0.05


def test_rbpf_finds_a_heading_the_ekf_cannot_linearise(drives):
    # a GPS that reports positions only (2 m noise) and a start at walking pace: the course
    # from smoothed positions says little (its sigma, from the fit, is ~50 deg). The start
    # says so: the RBPF spreads its particles' headings that wide (over the whole circle
    # beyond 90 deg) and lets the fixes choose; the EKF can only linearise about the course.
    # (By default the start waits for a fix whose course is known to 5 deg — 12 m/s here —
    # and then both filters do well.)
    # (the fixes modelled as white: with the Gauss-Markov state one drive settles on the
    # reversed heading — a car's NHC cannot tell forward from backward; see the CHANGELOG)
    upd = {
        "align_speed_mps": 0.7,
        "init_heading_sigma_deg": 0.5,  # no fix's course is that sharp: start at walking pace
        "rbpf_heading_sigma_deg": 5.0,
        "gnss_gm_sigma_m": 0.0,
    }
    cfg = _cfg(**upd)
    rms = {"ekf": [], "rbpf": []}
    for s in SEEDS:
        d = drives[s]
        nan = np.full_like(d.gnss_llh, np.nan)
        fixes = Fixes3D(d.gnss_t, d.gnss_llh, nan, d.gnss_std_ned, nan)
        for method in rms:
            sol = run_ins(cfg, d.imu_t, d.w_imu, d.f_imu, fixes, method, [], particles=50, seed=1)
            err = horizontal_error(sol, d.truth["t"], d.truth["llh"])
            ok = sol.t > sol.info["start_s"] + 30.0
            rms[method].append(float(np.sqrt(np.mean(err[ok] ** 2))))
            assert sol.info["initial_sigma_deg"]["course_from_velocity"] > 30.0
    # measured: the RBPF 1.7-3.6 m on every drive (the 2 m fixes' own level); the EKF
    # linearises about a course ~50 deg uncertain and is lost on two of six (68, 93 m)
    assert max(rms["rbpf"]) < 5.0, rms
    assert sum(r > 10.0 for r in rms["ekf"]) >= 2, rms


def test_covariance_propagated_at_20_hz_gives_the_every_sample_solution(drives):
    # the kernel propagates P over 50 ms stretches with their mean rate and force (the
    # nominal is mechanized at every 10 ms sample): on a simulated drive the solution moves
    # by millimetres against P propagated at every sample (measured: 17 and 8 mm at most,
    # 4 and 3 mm RMS, on drives 1 and 2) and the horizontal σ by 0.21 % at most (1e-5 in the
    # median)
    d = drives[1]
    out = [Outage(120.0, 20.0)]
    every = _drift(_cfg(covariance_rate_hz=100.0), d, "ekf", out)[0]
    at_20 = _drift(_cfg(), d, "ekf", out)[0]
    assert 1.0 / np.median(np.diff(d.imu_t)) == pytest.approx(100.0)
    r_n = 6.37e6  # metres per radian, near enough for millimetres
    dn = (at_20.llh[:, 0] - every.llh[:, 0]) * r_n
    de = (at_20.llh[:, 1] - every.llh[:, 1]) * r_n * np.cos(every.llh[:, 0])
    gap = np.hypot(dn, de)
    assert gap.max() < 0.05, gap.max()
    assert np.sqrt(np.mean(gap**2)) < 0.01
    np.testing.assert_allclose(at_20.std[:, :2], every.std[:, :2], rtol=5e-3)


def test_the_time_offset_state_finds_the_imu_clock_with_velocity_fixes(drives):
    # the IMU's clock set 80 ms behind the fixes' (and not): the state at the filter's time t
    # is the vehicle's at t + τ, for the fixes' positions and their velocities alike.
    # Measured at the end of drives 1 and 2: 0.074 and 0.080 s for 0.08, −0.005 and 0.001 for
    # 0; while the velocity rows left τ out (a·τ off) it found −0.026 and 0.034 for 0.08 and
    # −0.039 for 0
    cfg = _cfg(estimate_time_offset=True)
    for s in (1, 2):
        d = drives[s]
        for offset in (0.0, 0.08):
            sol = run_ins(cfg, d.imu_t - offset, d.w_imu, d.f_imu, _fixes(d), "ekf", [])
            assert abs(sol.time_offset[-1] - offset) < 0.01, (s, offset, sol.time_offset[-1])
