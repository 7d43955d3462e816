"""With S held at 0 and Gaussian priors and noise the model is linear-Gaussian: the particle
filter's posterior mean and variance must converge to an exact Kalman filter's as N grows.

The reference Kalman filter below is written from the model's documented equations (the
module docstring of :mod:`pfnav.models.along_track`), not from its code: states
[d, v, a, b, e] with e the GNSS Gauss–Markov error, which the particle filter marginalises
per particle and the reference carries as a state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.config import ModelConfig, SimulationConfig
from pfnav.filters.particle import ParticleFilterSettings, run_particle_filter
from pfnav.sim import simulate

SIG_B, TAU_B = 0.05, 200.0
Q_V, Q_J, N_A = 0.05, 1.0, 0.002
SIG_W, SIG_E, TAU_E = 0.5, 2.0, 30.0
D_SIG, V_SIG, A_SIG = 3.0, 1.0, 1.0


def linear_model():
    cfg = ModelConfig(
        acc_noise_density=N_A,
        jerk_noise_density=Q_J,
        velocity_noise_density=Q_V,
        bias_sigma=SIG_B,
        bias_tau_s=TAU_B,
        scale_sigma=0.0,
        gnss_sigma_m=SIG_W,
        gnss_gm_sigma_m=SIG_E,
        gnss_gm_tau_s=TAU_E,
        prior_d_mean=0.0,
        prior_d_sigma=D_SIG,
        prior_v_mean=0.0,
        prior_v_sigma=V_SIG,
        prior_a_sigma=A_SIG,
        # a vanishing uniform part: the bias prior is its Gauss–Markov law N(0, SIG_B²), and
        # the scale factor is 0 for good (no spread, no process noise)
        prior_bias_low=-1e-15,
        prior_bias_high=1e-15,
        prior_scale_low=-1e-15,
        prior_scale_high=1e-15,
    )
    return cfg.build()


def reference_kf(imu_t, acc, gnss_t, gnss_d):
    """Exact Kalman filter; returns means (K, 4) and variances (K, 4) of d, v, a, b."""
    x = np.zeros(5)
    p = np.diag([D_SIG**2, V_SIG**2, 0.0, SIG_B**2, SIG_E**2])
    means = np.empty((imu_t.size, 4))
    var = np.empty((imu_t.size, 4))
    g = 0
    t_fix_prev = None
    for k in range(imu_t.size):
        t_prev = imu_t[k - 1] if k else imu_t[0]
        while g < gnss_t.size and gnss_t[g] <= imu_t[k]:
            if gnss_t[g] < imu_t[0]:
                g += 1
                continue
            if t_fix_prev is not None:
                be = math.exp(-(gnss_t[g] - t_fix_prev) / TAU_E)
                f = np.eye(5)
                f[4, 4] = be
                x = f @ x
                p = f @ p @ f.T
                p[4, 4] += SIG_E**2 * (1 - be * be)
            t_fix_prev = gnss_t[g]
            tau = gnss_t[g] - t_prev
            h = np.array([1.0, tau, 0.5 * tau * tau, 0.0, 1.0])
            s = h @ p @ h + SIG_W**2
            kg = p @ h / s
            x = x + kg * (gnss_d[g] - h @ x)
            p = p - np.outer(kg, h @ p)
            g += 1
        if k > 0:
            dt = imu_t[k] - t_prev
            bb = math.exp(-dt / TAU_B)
            f = np.eye(5)
            f[0, 1], f[0, 2], f[1, 2], f[3, 3] = dt, 0.5 * dt * dt, dt, bb
            q = np.diag([0.0, Q_V**2 * dt, Q_J**2 * dt, SIG_B**2 * (1 - bb * bb), 0.0])
            if k == 1:
                q[2, 2] += A_SIG**2
            x = f @ x
            p = f @ p @ f.T + q
            h = np.array([0.0, 0.0, 1.0, 1.0, 0.0])
            s = h @ p @ h + N_A**2 / dt
            kg = p @ h / s
            x = x + kg * (acc[k] - h @ x)
            p = p - np.outer(kg, h @ p)
        means[k] = x[:4]
        var[k] = np.diag(p)[:4]
    return means, var


@pytest.fixture(scope="module")
def case():
    sim = simulate(SimulationConfig(duration_s=25.0, scale_turn_on=0.0, scale_sigma=0.0), 7)
    # cut an outage so the comparison also covers dead reckoning
    keep = ~((sim.gnss_t > 14.0) & (sim.gnss_t < 19.0))
    gt, gd = sim.gnss_t[keep], sim.gnss_d[keep]
    kf_mean, kf_var = reference_kf(sim.imu_t, sim.acc_x, gt, gd)
    return sim, gt, gd, kf_mean, kf_var


def pf_error(case, n, draws, seed=11):
    sim, gt, gd, kf_mean, kf_var = case
    settings = ParticleFilterSettings(
        particles=n, roughening=0.0, acceleration_draws=draws, seed=seed
    )
    res = run_particle_filter(linear_model(), settings, sim.imu_t, sim.acc_x, gt, gd)
    idx = np.searchsorted(sim.imu_t, [3.0, 8.0, 14.0, 18.9, 24.0])
    sd = np.sqrt(kf_var[idx])
    mean_err = np.abs(res.mean[idx, :4] - kf_mean[idx]) / sd  # in KF standard deviations
    var_ratio = res.std[idx, :4] ** 2 / kf_var[idx]
    return mean_err, var_ratio


def test_independent_draws_converge_to_the_kalman_filter(case):
    coarse, _ = pf_error(case, 1000, "independent")
    fine, ratio = pf_error(case, 100_000, "independent")
    # measured over seeds: ~0.2-0.4 σ at N = 1000, 0.04 σ at N = 100 000 (Monte Carlo error
    # that resampling accumulates shrinks as 1/sqrt(N)); 0.1 σ and 10 % in variance leave room
    # for that noise but not for a bias in the filter
    assert fine.max() < 0.1, fine
    assert np.all(np.abs(ratio - 1.0) < 0.1), ratio
    assert fine.mean() < coarse.mean()


def test_common_draws_converge_except_for_the_acceleration_draw(case):
    fine, ratio = pf_error(case, 20_000, "common")
    dvb = [0, 1, 3]
    # the shared draw moves the whole cloud by a velocity random walk of ~0.0014 m/s/√s,
    # a few hundredths of a posterior σ here (measured: <= 0.04 σ, variance within 3 %)
    assert fine[:, dvb].max() < 0.1, fine
    assert np.all(np.abs(ratio[:, dvb] - 1.0) < 0.1), ratio
    # the acceleration's spread lacks the draw's share: it can only be smaller than exact
    assert np.all(ratio[:, 2] <= 1.05)
