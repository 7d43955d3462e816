"""Rao-Blackwellised (marginalised) particle filter on the along-track model.

Given the scale factor ``S`` the model is linear and Gaussian in (d, v, a, b, e) (Schön,
Gustafsson & Nordlund 2005): particles carry ``S`` alone, where the nonlinearity (the product
``S·a``) and the non-Gaussian prior (a uniform turn-on interval) are, and each carries an exact
Kalman filter for the rest. A particle's weight is the predictive likelihood of the
accelerometer sample and the fixes under its own Kalman filter.

Every equation comes from the model (through the Kalman filters' compiled steps in
:mod:`pfnav.filters.kalman`); each particle's Kalman state is the six-state ``X`` of those
filters with its ``S`` pinned to the particle's value (zero variance). Resampling, roughening of
``S`` and the ESS trigger are those of the particle filter.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.filters.kalman import N_KF, E, gnss_error_predict, kf_predict, kf_scalar_update
from pfnav.filters.particle import (
    FilterDegeneracyError,
    ParticleFilterSettings,
    normalise_log_weights,
)
from pfnav.filters.resampling import RESAMPLER_CODES, draw_ancestors
from pfnav.filters.sequential import FilterResult, SequentialFilter, StepPlan
from pfnav.models.along_track import (
    N_STATES,
    A,
    AlongTrackModel,
    B,
    S,
    acc_jacobian_row,
    acc_mean,
    gnss_error_step,
    gnss_jacobian_row,
    gnss_mixture,
    kalman_transition,
    step_coefficients,
)


@njit(cache=True)
def _innovation_var(p: np.ndarray, h: np.ndarray, r: float) -> float:
    s = r
    for i in range(h.size):
        for j in range(h.size):
            s += h[i] * p[i, j] * h[j]
    return s


@njit(cache=True)
def _log_normal(nu: float, var: float) -> float:
    return -0.5 * (nu * nu / var + math.log(var))


@njit(cache=True)
def rbpf_steps(
    x: np.ndarray,
    p: np.ndarray,
    logw: np.ndarray,
    steps: tuple,
    gnss_state: np.ndarray,
    theta: np.ndarray,
    always: bool,
    ess_min: float,
    scheme: int,
    rough_k: float,
    out_mean: np.ndarray,
    out_std: np.ndarray,
    out_ess: np.ndarray,
    out_resampled: np.ndarray,
    snap_steps: np.ndarray,
    snap_w: np.ndarray,
    snap_mu: np.ndarray,
    snap_sd: np.ndarray,
    rng: np.random.Generator,
) -> int:
    """Run the RBPF over K prepared steps (particles: ``x`` (N, 6) Kalman means with column
    ``S`` the particle's scale factor, ``p`` (N, 6, 6) covariances). Returns −1 or the step
    at which every weight vanished."""
    dt, gamma, var_acc, use_acc, var_a_extra, fix_lo, fix_hi, fix_t, fix_tau, fix_z, fix_var = steps

    n = x.shape[0]
    f = np.zeros((N_KF, N_KF))
    q = np.zeros((N_KF, N_KF))
    h = np.zeros(N_KF)
    w = np.empty(n)
    n_snap = snap_steps.size
    s_i = 0
    for k in range(dt.size):
        lo = fix_lo[k]
        hi = fix_hi[k]
        # the GNSS error's step between fixes is the same for every particle
        n_fix = hi - lo
        be = np.ones(n_fix)
        qe = np.zeros(n_fix)
        first_fix = np.zeros(n_fix, dtype=np.bool_)
        for j in range(n_fix):
            if np.isfinite(gnss_state[0]):
                be[j], qe[j] = gnss_error_step(fix_t[lo + j] - gnss_state[0], theta)
            else:
                first_fix[j] = True
            gnss_state[0] = fix_t[lo + j]
        if use_acc[k]:
            sd_s = step_coefficients(dt[k], theta)[5]
            beta_s = step_coefficients(dt[k], theta)[4]
        for i in range(n):
            xi = x[i]
            pi = p[i]
            inc = 0.0
            for j in range(n_fix):
                if not first_fix[j]:
                    gnss_error_predict(xi, pi, be[j], qe[j])
                gnss_jacobian_row(fix_tau[lo + j], h)
                h[E] = 1.0
                nu = fix_z[lo + j]
                for m in range(N_KF):
                    nu -= h[m] * xi[m]
                s_nu = _innovation_var(pi, h, fix_var[lo + j])
                ll, p_in = gnss_mixture(nu, s_nu, theta)
                inc += ll
                if p_in >= 0.5:  # read as an outlier, the fix leaves the particle's filter alone
                    kf_scalar_update(xi, pi, h, fix_var[lo + j], nu)
            if use_acc[k]:
                s_new = beta_s * xi[S] + sd_s * rng.standard_normal()
                kalman_transition(dt[k], theta, s_new, var_a_extra[k], f, q)
                f[E, E] = 1.0
                kf_predict(xi, pi, f, q)
                xi[S] = s_new  # the particle's draw: S is known to its Kalman filter
                for m in range(N_KF):
                    pi[S, m] = 0.0
                    pi[m, S] = 0.0
                acc_jacobian_row(xi, h)
                nu = gamma[k] - acc_mean(xi[A], xi[B], xi[S])
                inc += _log_normal(nu, _innovation_var(pi, h, var_acc[k]))
                kf_scalar_update(xi, pi, h, var_acc[k], nu)
            logw[i] += inc
        lse, ess = normalise_log_weights(logw, w)
        if not np.isfinite(lse):
            return k
        # moments of the Gaussian mixture
        for j in range(N_STATES):
            mu = 0.0
            for i in range(n):
                mu += w[i] * x[i, j]
            var = 0.0
            for i in range(n):
                dev = x[i, j] - mu
                var += w[i] * (p[i, j, j] + dev * dev)
            out_mean[k, j] = mu
            out_std[k, j] = math.sqrt(max(var, 0.0))
        out_ess[k] = ess
        while s_i < n_snap and snap_steps[s_i] == k:
            for i in range(n):
                snap_w[s_i, i] = w[i]
                snap_mu[s_i, i] = x[i, 0]
                snap_sd[s_i, i] = math.sqrt(max(p[i, 0, 0], 0.0))
            s_i += 1
        if always or ess < ess_min:
            idx = draw_ancestors(scheme, w, rng)
            x[:, :] = x[idx].copy()
            p[:, :, :] = p[idx].copy()
            logw[:] = -math.log(n)
            out_resampled[k] = True
            if rough_k > 0.0 and n > 1:
                lo_s = x[0, S]
                hi_s = x[0, S]
                for i in range(n):
                    lo_s = min(lo_s, x[i, S])
                    hi_s = max(hi_s, x[i, S])
                sig = rough_k * (hi_s - lo_s) / n  # Gordon's K·E·N^(−1/d), d = 1
                if sig > 0.0:
                    for i in range(n):
                        x[i, S] += sig * rng.standard_normal()
        else:
            out_resampled[k] = False
    return -1


class RaoBlackwellisedParticleFilter(SequentialFilter):
    """Particles over the scale factor, a Kalman filter per particle for the rest.

    Parameters
    ----------
    model : AlongTrackModel
    settings : ParticleFilterSettings
        Particle count, resampling, roughening (of ``S``) and seed; the proposal settings do
        not apply (``S`` is drawn from its transition, the rest is exact).
    """

    def __init__(
        self,
        model: AlongTrackModel,
        settings: ParticleFilterSettings,
        d0: float | None = None,
        v0: float | None = None,
    ) -> None:
        super().__init__(model, d0, v0)
        self.settings = settings
        self.rng = np.random.default_rng(settings.seed)
        n = settings.particles
        mean, cov = model.prior_mean_cov(self.d_mean, self.v_mean)
        draws = model.sample_prior(n, self.rng, self.d_mean, self.v_mean)
        self.x = np.zeros((n, N_KF))
        self.x[:, :N_STATES] = mean
        self.x[:, S] = draws[:, S]
        self.p = np.zeros((n, N_KF, N_KF))
        self.p[:, :N_STATES, :N_STATES] = cov
        self.p[:, S, :] = 0.0
        self.p[:, :, S] = 0.0
        self.p[:, E, E] = model.gnss_gm_sigma_m**2
        self.logw = np.full(n, -math.log(n))

    def _run(self, plan: StepPlan) -> FilterResult:
        s = self.settings
        k = plan.t.size
        n = s.particles
        ns = plan.snap_steps.size
        mean = np.empty((k, N_STATES))
        std = np.empty((k, N_STATES))
        ess = np.empty(k)
        resampled = np.zeros(k, dtype=np.bool_)
        snap_w, snap_mu, snap_sd = np.empty((ns, n)), np.empty((ns, n)), np.empty((ns, n))
        status = rbpf_steps(
            self.x,
            self.p,
            self.logw,
            plan.kernel_args(),
            self.gnss_state,
            self.theta,
            s.resample == "always",
            s.ess_threshold * n,
            RESAMPLER_CODES[s.resampler],
            s.roughening,
            mean,
            std,
            ess,
            resampled,
            plan.snap_steps,
            snap_w,
            snap_mu,
            snap_sd,
            self.rng,
        )
        if status >= 0:
            raise FilterDegeneracyError(
                f"every particle weight vanished at t = {plan.t[status]:.3f} s "
                "(a measurement far outside the cloud, or a NaN in the input)"
            )
        mix = {float(ts): (snap_w[i], snap_mu[i], snap_sd[i]) for i, ts in enumerate(plan.snap_t)}
        return FilterResult(plan.t, mean, std, ess, resampled, snapshot_mixtures=mix)
