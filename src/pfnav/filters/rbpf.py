"""Rao-Blackwellised (marginalised) particle filter on the along-track model.

Given the scale factor ``S`` the model is linear and Gaussian in (d, v, a, b, e) (Schön,
Gustafsson & Nordlund 2005): particles carry ``S`` alone, where the nonlinearity (the product
``S·a``) and the non-Gaussian prior (a uniform turn-on interval) are, and each carries an exact
Kalman filter for the rest. A particle's weight is the predictive likelihood of the
accelerometer sample and the fixes under its own Kalman filter.

Every equation comes from the model (through the Kalman filters' compiled steps in
:mod:`pfnav.filters.kalman`); each particle's Kalman state is the six-state ``X`` of those
filters with its ``S`` pinned to the particle's value (zero variance). Resampling, roughening of
``S`` (:func:`pfnav.filters.resampling.resample_and_roughen`, d = 1, with the settings' kernel)
and the ESS trigger are those of the particle filter.

Heavy-tailed GNSS (``gnss_outlier_prob > 0``): a particle weighs each fix by the model's
two-component mixture, and its Kalman filter, whose posterior would be a two-component
mixture too, is collapsed onto the likelier component: a fix the particle reads as an outlier
(inlier probability < 1/2) leaves its Kalman filter alone. The smoother replays each line's
filter with the same decisions (recorded on the replay), so it smooths the filter that ran.

Gross fixes and the lockout, by the rule of every 1-D filter
(:func:`pfnav.models.along_track.judge_fix`) on the cloud's prediction of the fix (its
weighted mean innovation; variance: the mean of the particles' innovation variances plus
their innovations' spread): without the mixture a gross fix (NIS above the divergence
monitor's limit) moves no particle's filter and no weight; a run of rejected fixes on one
track (``GROSS_CONFIRM`` gross; more than ``outlier_release`` read by the cloud as outliers
under the mixture) re-initialises every particle's position on the fix
(:func:`pfnav.filters.kalman.kalman_reseed`), listed in ``reseeds``. The smoother's lines
replay both (``fix_take``).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit

from pfnav.filters.kalman import (
    GROSS_REASON,
    N_KF,
    E,
    gnss_error_predict,
    gross_nis_limit,
    gross_reseeds,
    kalman_reseed,
    kf_predict,
    kf_scalar_update,
)
from pfnav.filters.particle import (
    FilterDegeneracyError,
    ParticleFilterSettings,
    normalise_log_weights,
)
from pfnav.filters.particle_smoother import heaviest_lines
from pfnav.filters.resampling import RESAMPLER_CODES, resample_and_roughen
from pfnav.filters.sequential import FilterResult, SequentialFilter, StepPlan
from pfnav.models.along_track import (
    FIX_REJECTED,
    FIX_RELEASED,
    FIX_TAKEN,
    GS_RESEEDS,
    GS_RUN_SUMS,
    N_OUT,
    N_STATES,
    TH_GNSS_ADAPT,
    TH_OUTLIER_P,
    A,
    AlongTrackModel,
    B,
    S,
    acc_jacobian_row,
    acc_mean,
    gnss_error_step,
    gnss_fix_variance,
    gnss_jacobian_row,
    gnss_mixture,
    gnss_sigma_scale,
    judge_fix,
    kalman_transition,
    step_coefficients,
    track_moments,
    track_share,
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
    kernel: int,
    shrink_a: float,
    gross_limit: float,
    outlier_release: int,
    out_reseed: np.ndarray,
    out_mean: np.ndarray,
    out_std: np.ndarray,
    out_ess: np.ndarray,
    out_resampled: np.ndarray,
    snap_steps: np.ndarray,
    snap_w: np.ndarray,
    snap_mu: np.ndarray,
    snap_sd: np.ndarray,
    rng: np.random.Generator,
    res_slot: np.ndarray,
    res_idx: np.ndarray,
    res_n: np.ndarray,
    watch_idx: np.ndarray,
    watch_s: np.ndarray,
    watch_take: np.ndarray,
    fix_nis: np.ndarray,
    fix_lam: np.ndarray,
) -> int:
    """Run the RBPF over K prepared steps (particles: ``x`` (N, 6) Kalman means with column
    ``S`` the particle's scale factor, ``p`` (N, 6, 6) covariances). Returns −1 or the step
    at which every weight vanished.

    For the smoother: ``res_slot`` (K, or none) gets each step's resampling slot (−1: none)
    and ``res_idx[slot]`` its ancestors (``res_n[0]`` counts them); on the replay,
    ``watch_s[k, m]`` (or none) gets the scale factor of particle ``watch_idx[k, m]`` after
    step k — the S path of an ancestral line — and ``watch_take[j, m]`` what that
    particle's Kalman filter did with fix j (``FIX_TAKEN``; ``FIX_REJECTED``: read as an
    outlier by it, or gross by the cloud; ``FIX_RELEASED``: re-seeded on it). ``gross_limit``
    and ``outlier_release``: the gross-fix rule's (:func:`judge_fix`); ``out_reseed[k]`` the
    NIS sum, negated, of a run that re-seeded in step k (else left). ``kernel`` and
    ``shrink_a``: the roughening of ``S``
    (:meth:`~pfnav.filters.particle.ParticleFilterSettings.roughening_kernel`). ``fix_nis[j]``
    (or none) gets fix j's normalised innovation squared against the cloud before it is
    used (the mixture's mean innovation squared over its variance), for the consistency
    monitor."""
    (dt, gamma, var_acc, use_acc, var_a_extra, fix_lo, fix_hi) = steps[:7]
    fix_t, fix_tau, fix_z, fix_var, fix_jump = steps[7:]

    n = x.shape[0]
    c_track = track_share(theta)
    f = np.zeros((N_KF, N_KF))
    q = np.zeros((N_KF, N_KF))
    h = np.zeros(N_KF)
    w = np.empty(n)
    inc = np.empty(n)
    nu_i = np.empty(n)
    s_i = np.empty(n)
    ll_i = np.empty(n)
    pin_i = np.empty(n)
    heavy = theta[TH_OUTLIER_P] > 0.0
    n_snap = snap_steps.size
    n_watch = watch_s.shape[1] if watch_s.shape[0] > 0 else 0
    rough_cols = np.array([S], dtype=np.int64)
    snap_i = 0
    for k in range(dt.size):
        lo = fix_lo[k]
        hi = fix_hi[k]
        inc[:] = 0.0
        for jj in range(lo, hi):
            # the GNSS error's step to the fix is the same for every particle
            first_fix = not np.isfinite(gnss_state[0])
            dt_fix = 0.0 if first_fix else fix_t[jj] - gnss_state[0]
            be, qe = 1.0, 0.0
            if not first_fix:
                be, qe = gnss_error_step(fix_t[jj] - gnss_state[0], theta)
                if fix_jump[jj] > 0.0:  # a gap's doubt (untouched elsewhere: bit for bit)
                    qe = math.sqrt(qe * qe + fix_jump[jj])
            gnss_state[0] = fix_t[jj]
            gnss_jacobian_row(fix_tau[jj], h)
            h[E] = 1.0
            # every particle's prediction of the fix, then the cloud's (its weights'
            # mixture: mean innovation, variance with the innovations' spread), the fix's
            # variance as the fixes' scale says (exactly the declared one with it off)
            r_j = gnss_sigma_scale(gnss_state) * fix_var[jj]
            w_max = logw.max()
            w_sum = nu_bar = nu_sq = s_bar = p_cloud = 0.0
            for i in range(n):
                xi = x[i]
                pi = p[i]
                if not first_fix:
                    gnss_error_predict(xi, pi, be, qe)
                nu = fix_z[jj]
                for m in range(N_KF):
                    nu -= h[m] * xi[m]
                nu_i[i] = nu
                s_i[i] = _innovation_var(pi, h, r_j)
                ll_i[i], pin_i[i] = gnss_mixture(nu, s_i[i], theta)
                wi = math.exp(logw[i] - w_max)
                w_sum += wi
                nu_bar += wi * nu
                nu_sq += wi * nu * nu
                s_bar += wi * s_i[i]
                p_cloud += wi * pin_i[i]
            nu_bar /= w_sum
            var_pred = s_bar / w_sum + max(nu_sq / w_sum - nu_bar * nu_bar, 0.0)
            if fix_nis.size > 0:
                fix_nis[jj] = nu_bar * nu_bar / var_pred
            verdict = judge_fix(
                gnss_state, fix_t[jj], nu_bar, var_pred, heavy, p_cloud / w_sum, gross_limit,
                outlier_release,
            )[0]  # fmt: skip
            r_used = r_j
            if verdict == FIX_TAKEN and theta[TH_GNSS_ADAPT] > 0.0:
                r_used = gnss_fix_variance(
                    gnss_state, dt_fix, nu_bar, var_pred - r_j, fix_var[jj], theta
                )
                for i in range(n):
                    ll_i[i], pin_i[i] = gnss_mixture(nu_i[i], s_i[i] - r_j + r_used, theta)
            if fix_lam.size > 0:
                fix_lam[jj] = r_used / fix_var[jj]
            if verdict == FIX_RELEASED:
                # the cloud is lost, not the fixes wrong: every particle's filter onto the
                # fix (which it uses up), the weights kept (the accelerometer shaped them)
                gnss_state[GS_RESEEDS] += 1.0
                out_reseed[k] = -gnss_state[GS_RUN_SUMS + 5]
                for i in range(n):
                    kalman_reseed(x[i], p[i], fix_tau[jj], fix_z[jj], fix_var[jj], theta)
            for i in range(n):
                if verdict == FIX_RELEASED or (verdict == FIX_REJECTED and not heavy):
                    code = verdict  # a gross fix moves no filter and no weight
                else:
                    inc[i] += ll_i[i]
                    # read as an outlier, the fix leaves the particle's filter alone
                    code = FIX_TAKEN if pin_i[i] >= 0.5 else FIX_REJECTED
                    if code == FIX_TAKEN:
                        kf_scalar_update(x[i], p[i], h, r_used, nu_i[i])
                for mm in range(n_watch):
                    if watch_idx[k, mm] == i:
                        watch_take[jj, mm] = code
        if use_acc[k]:
            sd_s = step_coefficients(dt[k], theta)[5]
            beta_s = step_coefficients(dt[k], theta)[4]
        for i in range(n):
            xi = x[i]
            pi = p[i]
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
                inc[i] += _log_normal(nu, _innovation_var(pi, h, var_acc[k]))
                kf_scalar_update(xi, pi, h, var_acc[k], nu)
            logw[i] += inc[i]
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
        if out_mean.shape[1] > N_STATES:
            # the distance along the track: each particle's d + c·e, mixed
            mu = m2 = 0.0
            for i in range(n):
                zi, vi = track_moments(
                    x[i, 0], x[i, E], p[i, 0, 0], p[i, E, E], p[i, 0, E], c_track
                )
                mu += w[i] * zi
                m2 += w[i] * (vi + zi * zi)
            out_mean[k, N_STATES] = mu
            out_std[k, N_STATES] = math.sqrt(max(m2 - mu * mu, 0.0))
        out_ess[k] = ess
        for m in range(n_watch):
            watch_s[k, m] = x[watch_idx[k, m], S]
        if res_slot.size > 0:
            res_slot[k] = -1
        while snap_i < n_snap and snap_steps[snap_i] == k:
            for i in range(n):
                snap_w[snap_i, i] = w[i]
                snap_mu[snap_i, i] = x[i, 0]
                snap_sd[snap_i, i] = math.sqrt(max(p[i, 0, 0], 0.0))
            snap_i += 1
        if always or ess < ess_min:
            # S alone is sampled (d = 1); the Kalman parts travel with their particle, and
            # with S known to them (no variance) a jittered S is as consistent as the copy's
            idx = resample_and_roughen(
                x, w, rough_cols, scheme, kernel, rough_k, shrink_a, -1, -1, 0.0, rng
            )
            if res_slot.size > 0:
                res_slot[k] = res_n[0]
                res_idx[res_n[0]] = idx
                res_n[0] += 1
            p[:, :, :] = p[idx].copy()
            logw[:] = -math.log(n)
            out_resampled[k] = True
        else:
            out_resampled[k] = False
    return -1


class RaoBlackwellisedParticleFilter(SequentialFilter):
    """Particles over the scale factor, a Kalman filter per particle for the rest.

    Parameters
    ----------
    model : AlongTrackModel
    settings : ParticleFilterSettings
        Particle count, resampling, roughening (of ``S``, d = 1: Gordon's or Liu–West's as
        the settings say) and seed; the proposal settings do
        not apply (``S`` is drawn from its transition, the rest is exact).
    smooth : bool
        Keep what :meth:`smoothed` needs (the ancestors of every resampling, the start).
    """

    def __init__(
        self,
        model: AlongTrackModel,
        settings: ParticleFilterSettings,
        d0: float | None = None,
        v0: float | None = None,
        smooth: bool = False,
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
        self.reseeds: list[dict] = []
        # per block: fix times, NIS, the variance scale each fix was used with
        self.fix_nis: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        # a gross fix: one whose NIS alone would trip the particle filter's monitor
        self.gross_limit = gross_nis_limit(settings.monitor_fixes, settings.monitor_false_alarm)
        self.smooth = bool(smooth)
        self._blocks: list[tuple] = []  # per block: its plan, resampling slots and ancestors
        self._start = (
            (self.x.copy(), self.p.copy(), self.logw.copy(), self.gnss_state.copy(),
             self.rng.bit_generator.state)
            if self.smooth else None
        )  # fmt: skip

    def _kernel(
        self,
        state: tuple,
        plan: StepPlan,
        out: tuple,
        snaps: tuple,
        rng,
        rec: tuple,
        watch: tuple,
        reseed_nis: np.ndarray,
        fix_nis: np.ndarray | None = None,
        fix_lam: np.ndarray | None = None,
    ) -> int:
        """One call of :func:`rbpf_steps`: the forward run (``_run``) and the smoother's replay
        share it."""
        s = self.settings
        n = s.particles
        x, p, logw, gnss_state = state
        return rbpf_steps(
            x,
            p,
            logw,
            plan.kernel_args(),
            gnss_state,
            self.theta,
            s.resample == "always",
            s.ess_threshold * n,
            RESAMPLER_CODES[s.resampler],
            s.roughening,
            *s.roughening_kernel(),
            self.gross_limit,
            s.outlier_release,
            reseed_nis,
            *out,
            plan.snap_steps,
            *snaps,
            rng,
            *rec,
            *watch,
            np.empty(0) if fix_nis is None else fix_nis,
            np.empty(0) if fix_lam is None else fix_lam,
        )

    def _run(self, plan: StepPlan) -> FilterResult:
        s = self.settings
        k = plan.t.size
        n = s.particles
        ns = plan.snap_steps.size
        mean = np.empty((k, N_OUT))
        std = np.empty((k, N_OUT))
        ess = np.empty(k)
        resampled = np.zeros(k, dtype=np.bool_)
        snap_w, snap_mu, snap_sd = np.empty((ns, n)), np.empty((ns, n)), np.empty((ns, n))
        kk = k if self.smooth else 0
        rec = (np.empty(kk, np.int64), np.empty((kk, n), np.int64), np.zeros(1, np.int64))
        reseed_nis = np.full(k, np.nan)
        fix_nis = np.full(plan.fix_t.size, np.nan)
        fix_lam = np.full(plan.fix_t.size, np.nan)
        status = self._kernel(
            (self.x, self.p, self.logw, self.gnss_state),
            plan,
            (mean, std, ess, resampled),
            (snap_w, snap_mu, snap_sd),
            self.rng,
            rec,
            (np.empty((0, 1), np.int64), np.empty((0, 1)), np.empty((0, 1), np.int8)),
            reseed_nis,
            fix_nis,
            fix_lam,
        )
        self.fix_nis.append((plan.fix_t.copy(), fix_nis, fix_lam))
        if self.smooth:
            # the smoother's line filters use each fix with the variance this run used
            used = replace(
                plan, fix_var=plan.fix_var * np.where(np.isfinite(fix_lam), fix_lam, 1.0)
            )
            self._blocks.append((used, rec[0], rec[1][: int(rec[2][0])].copy()))
        if status >= 0:
            raise FilterDegeneracyError(
                f"every particle weight vanished at t = {plan.t[status]:.3f} s "
                "(a measurement far outside the cloud, or a NaN in the input)"
            )
        heavy = self.model.gnss_outlier_prob > 0.0
        reason = (
            f"{s.outlier_release + 1} fixes read as outliers in a row on one track"
            if heavy
            else GROSS_REASON
        )
        self.reseeds.extend(gross_reseeds(plan.t, reseed_nis, reason))
        mix = {float(ts): (snap_w[i], snap_mu[i], snap_sd[i]) for i, ts in enumerate(plan.snap_t)}
        return FilterResult.from_outputs(plan.t, mean, std, ess, resampled, snapshot_mixtures=mix)

    def smoothed(
        self, lines: int = 16, weight_share: float = 0.999
    ) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed means and standard deviations (K, 5) of the states
        (:meth:`smoothed_outputs` without the distance along the track)."""
        mean, std = self.smoothed_outputs(lines, weight_share)
        return mean[:, :N_STATES], std[:, :N_STATES]

    def smoothed_outputs(
        self, lines: int = 16, weight_share: float = 0.999
    ) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed means and standard deviations (K, N_OUT: the states and the distance
        along the track) of every output so far: the RTS
        smoother run along the surviving ancestral lines, mixed by their final weights.

        Given its line's S path a particle's Kalman filter is exact and linear, so its
        conditional smoother is the Rauch–Tung–Striebel pass of that filter: each line is
        traced back through the recorded resamplings, its S path and its fix decisions (which
        fixes its filter took, which it read as outliers) read off a replay of the filter
        (same random stream, the same particles), and the Kalman filter with that S given and
        those fixes taken (:func:`pfnav.filters.kalman.kalman_steps`, ``s_path`` and
        ``fix_take``) re-run with its smoother: the line's filter is the particle's, bit for
        bit up to rounding, so the smoother smooths the filter that ran, outlier model
        included. (The decisions stay the forward filter's: a fix read as an outlier on the
        way forward is not reconsidered in the light of later data.) Backward simulation would
        instead redraw each S path from the transition density, but S moves by ~10⁻⁵ a
        sample: the lines the filter already carries are the posterior's paths, and their
        Kalman parts are what smoothing changes. The heaviest lines holding ``weight_share``
        of the final weight are used, at most ``lines`` of them (their weights
        renormalised): the cost is that many Kalman smoothers."""
        if not self.smooth:
            raise ValueError("the filter was not built with smooth=True")
        if sum(b[0].t.size for b in self._blocks) == 0:
            return np.empty((0, N_OUT)), np.empty((0, N_OUT))
        s_path, take, w_line = self._lines(lines, weight_share)
        return self._mixed_line_smoothers(s_path, take, w_line)

    def _lines(self, lines: int, weight_share: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The heaviest final particles' lines: their S paths (K, m), which fixes their Kalman
        filters took (F, m) and their renormalised final weights (m,)."""
        plans = [b[0] for b in self._blocks]
        k = sum(pl.t.size for pl in plans)
        chosen, w_line = heaviest_lines(self.logw, lines, weight_share)
        m = chosen.size
        # each line's particle at every output (a step's output comes before its resampling)
        res_step = np.concatenate(
            [
                np.flatnonzero(b[1] >= 0) + k0
                for b, k0 in zip(self._blocks, self._offsets(), strict=True)
            ]
        ).astype(np.int64)
        res_idx = np.concatenate([b[2] for b in self._blocks])
        watch = np.empty((k, m), dtype=np.int64)
        cur, hi = chosen.astype(np.int64), k
        for r, anc in zip(res_step[::-1], res_idx[::-1], strict=True):  # per resampling
            watch[r + 1 : hi] = cur
            cur = anc[cur]
            watch[r] = cur
            hi = r
        watch[:hi] = cur
        # the replay, reading the lines' S paths and fix decisions
        x, p, logw, gnss_state, rng_state = (
            c.copy() if isinstance(c, np.ndarray) else c for c in self._start
        )
        rng = np.random.default_rng()
        rng.bit_generator.state = rng_state
        s_path = np.empty((k, m))
        take = np.full((sum(pl.fix_t.size for pl in plans), m), FIX_TAKEN, dtype=np.int8)
        none = (np.empty(0, np.int64), np.empty((0, 1), np.int64), np.zeros(1, np.int64))
        f0 = 0
        for pl, k0 in zip(plans, self._offsets(), strict=True):
            kb, nf = pl.t.size, pl.fix_t.size
            out = (np.empty((kb, N_STATES)), np.empty((kb, N_STATES)), np.empty(kb),
                   np.zeros(kb, dtype=np.bool_))  # fmt: skip
            watch_b = (watch[k0 : k0 + kb], s_path[k0 : k0 + kb], take[f0 : f0 + nf])
            ns = pl.snap_steps.size
            snaps = (
                np.empty((ns, self.settings.particles)),
                np.empty((ns, self.settings.particles)),
                np.empty((ns, self.settings.particles)),
            )
            self._kernel((x, p, logw, gnss_state), pl, out, snaps, rng, none, watch_b, np.empty(kb))
            f0 += nf
        return s_path, take, w_line

    def _line_filter(self, s_path: np.ndarray, take: np.ndarray | None):
        """One line's Kalman filter (with its smoother's records) run forward over every
        block: S given as ``s_path`` (K,), the fixes flagged in ``take`` (F,) taken (None:
        every fix)."""
        from pfnav.filters.kalman import KalmanFilter  # its smoother, re-run per line

        kf = KalmanFilter(self.model, "ekf", d0=self.d_mean, v0=self.v_mean, smooth=True)
        kf.theta = kf.theta.copy()
        kf.theta[TH_GNSS_ADAPT] = 0.0  # the fixes' variances are the forward run's already
        kf.s_path = s_path
        kf.fix_take = take
        for b in self._blocks:
            kf._run(b[0])
        return kf

    def _mixed_line_smoothers(
        self, s_path: np.ndarray, take: np.ndarray | None, w_line: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Each line's Kalman smoother, and their mixture by ``w_line``."""
        # the mixture's moments accumulated line by line about the first line's mean (no
        # cancellation, and no line's moments kept: an hour's would be ~30 MB a line)
        mean = var = ref = None
        for j in range(w_line.size):
            kf = self._line_filter(s_path[:, j], None if take is None else take[:, j])
            mu, sd = kf.smoothed_outputs()
            del kf  # its records go before the next line's
            if ref is None:
                ref, mean, var = mu, np.zeros_like(mu), np.zeros_like(mu)
            dev = mu - ref
            mean += w_line[j] * dev
            var += w_line[j] * (sd**2 + dev**2)
        var = np.maximum(var - mean**2, 0.0)
        mean += ref
        return mean, np.sqrt(var)

    def _offsets(self) -> list[int]:
        out, k0 = [], 0
        for b in self._blocks:
            out.append(k0)
            k0 += b[0].t.size
        return out
