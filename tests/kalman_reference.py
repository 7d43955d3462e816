"""An exact Kalman filter for the along-track model with S held at 0, written from the
model's documented equations (the module docstring of :mod:`pfnav.models.along_track`), not
from its code: states [d, v, a, b, e], e the GNSS Gauss–Markov error (which the particle filter
marginalises per particle and the package's Kalman filters carry as a state)."""

from __future__ import annotations

import math

import numpy as np

from pfnav.config import ModelConfig
from pfnav.models.along_track import AlongTrackModel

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
    return AlongTrackModel.from_config(cfg)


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


def reference_fixed_point(imu_t, acc, gnss_t, gnss_d, k_fix):
    """The smoothed mean and variance of d, v, a, b at IMU sample ``k_fix`` given all the data,
    by fixed-point smoothing: the exact filter above on the state augmented with a copy of
    x(t_k) frozen from that sample on (no motion, no noise), whose estimate at the end is the
    smoothed one (Gelb 1974, §5.2) — a way to the smoothed law that shares nothing with a
    backward pass."""
    n = 5
    x = np.zeros(2 * n)
    p = np.zeros((2 * n, 2 * n))
    p[:n, :n] = np.diag([D_SIG**2, V_SIG**2, 0.0, SIG_B**2, SIG_E**2])
    g = 0
    t_fix_prev = None

    def freeze():
        # the copy takes the state as it is now: x' = x, with their covariances
        x[n:] = x[:n]
        p[n:, :] = 0.0
        p[:, n:] = 0.0
        p[n:, :n] = p[:n, :n]
        p[:n, n:] = p[:n, :n]
        p[n:, n:] = p[:n, :n]

    frozen = False
    for k in range(imu_t.size):
        t_prev = imu_t[k - 1] if k else imu_t[0]
        while g < gnss_t.size and gnss_t[g] <= imu_t[k]:
            if gnss_t[g] < imu_t[0]:
                g += 1
                continue
            if t_fix_prev is not None:
                be = math.exp(-(gnss_t[g] - t_fix_prev) / TAU_E)
                f = np.eye(2 * n)
                f[4, 4] = be
                x = f @ x
                p = f @ p @ f.T
                p[4, 4] += SIG_E**2 * (1 - be * be)
            t_fix_prev = gnss_t[g]
            tau = gnss_t[g] - t_prev
            h = np.zeros(2 * n)
            h[:5] = [1.0, tau, 0.5 * tau * tau, 0.0, 1.0]
            s = h @ p @ h + SIG_W**2
            kg = p @ h / s
            x = x + kg * (gnss_d[g] - h @ x)
            p = p - np.outer(kg, h @ p)
            g += 1
        if k > 0:
            if k == k_fix + 1 and not frozen:
                # the fixes that fall after t_k measure the state at t_k (the filter's own
                # model): the copy is taken once they are in, before the motion
                freeze()
                frozen = True
            dt = imu_t[k] - t_prev
            bb = math.exp(-dt / TAU_B)
            f = np.eye(2 * n)
            f[0, 1], f[0, 2], f[1, 2], f[3, 3] = dt, 0.5 * dt * dt, dt, bb
            q = np.zeros((2 * n, 2 * n))
            q[:n, :n] = np.diag([0.0, Q_V**2 * dt, Q_J**2 * dt, SIG_B**2 * (1 - bb * bb), 0.0])
            if k == 1:
                q[2, 2] += A_SIG**2
            x = f @ x
            p = f @ p @ f.T + q
            h = np.zeros(2 * n)
            h[[2, 3]] = 1.0
            s = h @ p @ h + N_A**2 / dt
            kg = p @ h / s
            x = x + kg * (acc[k] - h @ x)
            p = p - np.outer(kg, h @ p)
    if not frozen:
        return x[:4], np.diag(p)[:4]
    return x[n : n + 4], np.diag(p)[n : n + 4]
