"""Sequential importance resampling over the along-track model, batch and online.

The algorithm (Gordon et al. 1993; Arulampalam et al. 2002) knows nothing of navigation: the
model's compiled steps (:func:`~pfnav.models.along_track.gnss_update_particles` weighs the
particles on a fix, :func:`~pfnav.models.along_track.transition_particles` moves them);
this module keeps log-domain weights, normalises them with log-sum-exp, measures the effective
sample size, resamples and roughens, and summarises the cloud. The whole per-sample loop runs in
one compiled kernel; the Python around it validates, prepares arrays and allocates outputs.

Batch (:func:`run_particle_filter`) and online (:class:`ParticleFilter`) call the same kernel
with the same random stream (a :class:`numpy.random.Generator` whose state is carried between
calls), so for the same inputs and seed they give identical estimates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import chdtri

from pfnav import progress
from pfnav.config import FilterConfig
from pfnav.filters.particle_smoother import (
    new_records,
    no_smoothing,
    pf_backward,
    smoothed_step,
)
from pfnav.filters.resampling import (
    RESAMPLER_CODES,
    ROUGHEN_GORDON,
    ROUGHEN_LIU_WEST,
    ROUGHEN_OFF,
    liu_west_coefficients,
    resample_and_roughen,
)
from pfnav.filters.sequential import (
    FilterResult,
    SequentialFilter,
    StepPlan,
    initial_guess,
)
from pfnav.models.along_track import (
    CV_D,
    CV_E,
    CV_V,
    E_MEAN,
    GROSS_CONFIRM,
    N_COLUMNS,
    N_OUT,
    N_STATES,
    ROUGHEN_COUPLING,
    SAMPLED_COLUMNS,
    AlongTrackModel,
    D,
    V,
    gnss_update_particles,
    track_moments,
    track_share,
    transition_particles,
)

PROPOSALS: tuple[str, ...] = ("optimal", "prior")
RESAMPLE_MODES: tuple[str, ...] = ("always", "ess")
POSITION_MODES: tuple[str, ...] = ("marginalised", "sampled")


class FilterDegeneracyError(RuntimeError):
    """Every particle's weight is zero or not a number: the filter cannot go on."""


@dataclass(frozen=True)
class ParticleFilterSettings:
    """How the particle filter runs (the model says what is estimated).

    Parameters
    ----------
    particles : int
        Number of particles N (≥ 1).
    position : {"marginalised", "sampled"}
        "marginalised": given its acceleration path a particle's position and velocity are
        linear-Gaussian, so each carries their Kalman mean (one covariance for the cloud) and
        every fix corrects them; the particles sample acceleration, bias and scale factor.
        "sampled": all five states are samples, as in the paper.
    proposal : {"optimal", "prior"}
        "optimal": the locally optimal proposal for the acceleration; "prior": the paper's
        bootstrap filter (eq. 12).
    acceleration_draws : {"common", "independent"}
        With the optimal proposal: one acceleration innovation shared by all particles per
        sample (common random numbers, see :func:`~pfnav.models.along_track.transition_particles`)
        or one per particle.
    outlier_release : int
        With a heavy-tailed GNSS likelihood: after this many fixes in a row that the cloud
        reads as outliers, the next is forced in (see
        :func:`~pfnav.models.along_track.gnss_update_particles`).
    resampler : {"systematic", "stratified", "multinomial", "residual"}
    resample : {"always", "ess"}
        Resample at every step (the paper) or when ESS < ``ess_threshold``·N.
    ess_threshold : float
        Fraction of N, in (0, 1].
    roughening : float
        Gordon's K: after resampling each sampled column j is jittered with
        σ_j = K·E_j·N^(−1/d), E_j the range (max − min) of the resampled particles in that
        column and d the number of sampled columns (3 with ``position = "marginalised"``, 5
        with ``"sampled"``; see :func:`~pfnav.filters.resampling.resample_and_roughen`).
        0 disables roughening (either kernel).
    roughening_preserve_variance : bool
        True: Liu & West's (2001) kernel shrinkage instead of Gordon's jitter — each copy
        pulled towards the weighted mean and jittered with h² times the weighted covariance
        (full: correlations kept), so the cloud's mean and covariance are preserved in
        expectation; its size is set by ``roughening_discount``, and K only switches it on.
        False: Gordon's roughening, which adds σ_j² at every resampling.
    roughening_discount : float
        Liu & West's discount δ in (1/3, 1]: shrinkage a = (3δ − 1)/(2δ), jitter h² = 1 − a²
        (δ = 0.96: a = 0.979, h = 0.20).
    monitor_fixes : int
        Divergence monitor: the run of fixes whose normalised innovations² under the cloud's
        predictive distribution it sums (a χ² variable with this many degrees of freedom while
        the cloud is with the fixes); 0 disables.
    monitor_false_alarm : float
        The probability that a cloud that is with the fixes exceeds the limit on a given run
        (the limit is χ²_M's upper quantile of this probability). Runs overlap, one per fix:
        10⁻⁶ is one false re-seed in about 55 hours of 5 Hz fixes.
    seed : int
        Seed of the filter's random stream.
    """

    particles: int = 100
    position: str = "marginalised"
    proposal: str = "optimal"
    acceleration_draws: str = "common"
    outlier_release: int = 8
    resampler: str = "systematic"
    resample: str = "ess"
    ess_threshold: float = 0.5
    roughening: float = 0.2
    roughening_preserve_variance: bool = True
    roughening_discount: float = 0.96
    monitor_fixes: int = 5
    monitor_false_alarm: float = 1e-6
    seed: int = 0

    @classmethod
    def from_config(cls, c: FilterConfig) -> ParticleFilterSettings:
        """The settings a ``[filter]`` section describes."""
        return cls(
            particles=c.particles,
            position=c.position,
            proposal=c.proposal,
            acceleration_draws=c.acceleration_draws,
            outlier_release=c.gnss_gate_release,
            resampler=c.resampler,
            resample=c.resample,
            ess_threshold=c.ess_threshold,
            roughening=c.roughening,
            roughening_preserve_variance=c.roughening_preserve_variance,
            roughening_discount=c.roughening_discount,
            monitor_false_alarm=c.monitor_false_alarm,
            monitor_fixes=c.monitor_fixes,
            seed=c.seed,
        )

    def __post_init__(self) -> None:
        if self.particles < 1:
            raise ValueError(f"particles must be at least 1, got {self.particles}")
        if self.position not in POSITION_MODES:
            raise ValueError(f"position must be one of {POSITION_MODES}, got {self.position!r}")
        if not 0.0 < self.monitor_false_alarm < 1.0 or self.monitor_fixes < 0:
            raise ValueError("monitor_false_alarm must lie in (0, 1), monitor_fixes be >= 0")
        if self.proposal not in PROPOSALS:
            raise ValueError(f"proposal must be one of {PROPOSALS}, got {self.proposal!r}")
        if self.acceleration_draws not in ("common", "independent"):
            raise ValueError("acceleration_draws must be 'common' or 'independent'")
        if self.resampler not in RESAMPLER_CODES:
            raise ValueError(f"resampler must be one of {tuple(RESAMPLER_CODES)}")
        if self.resample not in RESAMPLE_MODES:
            raise ValueError(f"resample must be one of {RESAMPLE_MODES}")
        if not 0.0 < self.ess_threshold <= 1.0:
            raise ValueError("ess_threshold must lie in (0, 1]")
        if self.roughening < 0.0:
            raise ValueError("roughening must be non-negative")
        if not 1.0 / 3.0 < self.roughening_discount <= 1.0:
            raise ValueError("roughening_discount must lie in (1/3, 1]")

    def roughening_kernel(self) -> tuple[int, float]:
        """The kernel code and Liu–West shrinkage ``a`` that
        :func:`~pfnav.filters.resampling.resample_and_roughen` takes for these settings."""
        if self.roughening <= 0.0:
            return ROUGHEN_OFF, 1.0
        if self.roughening_preserve_variance:
            return ROUGHEN_LIU_WEST, liu_west_coefficients(self.roughening_discount)[0]
        return ROUGHEN_GORDON, 1.0


# --- compiled pieces ------------------------------------------------------------------------
@njit(cache=True)
def normalise_log_weights(logw: np.ndarray, w: np.ndarray | None = None) -> tuple[float, float]:
    """Normalise log-weights in place with log-sum-exp (and fill ``w`` with the weights).

    Returns ``(log_normaliser, ess)``; ``log_normaliser`` is NaN when no weight is positive
    and finite (then ``logw`` is left unchanged and the caller must stop).
    """
    n = logw.size
    m = -np.inf
    for i in range(n):
        if logw[i] > m:
            m = logw[i]
    if not np.isfinite(m):
        return np.nan, 0.0
    buf = np.empty(n) if w is None else w
    acc = 0.0
    for i in range(n):
        buf[i] = math.exp(logw[i] - m)
        acc += buf[i]
    lse = m + math.log(acc)
    inv = 1.0 / acc
    s2 = 0.0
    for i in range(n):
        logw[i] -= lse
        buf[i] *= inv
        s2 += buf[i] * buf[i]
    return lse, 1.0 / s2


@njit(cache=True)
def weighted_moments(x: np.ndarray, w: np.ndarray, mean: np.ndarray, std: np.ndarray) -> None:
    """Weighted mean and standard deviation of the columns of ``x`` (normalised weights)."""
    n, m = x.shape
    mean[:] = 0.0
    for i in range(n):
        wi = w[i]
        for j in range(m):
            mean[j] += wi * x[i, j]
    var = np.zeros(m)
    for i in range(n):
        wi = w[i]
        for j in range(m):
            dev = x[i, j] - mean[j]
            var[j] += wi * dev * dev
    for j in range(m):
        std[j] = math.sqrt(var[j])


@njit(cache=True)
def pf_steps(
    x: np.ndarray,
    logw: np.ndarray,
    cov: np.ndarray,
    steps: tuple,
    gnss_state: np.ndarray,
    theta: np.ndarray,
    options: tuple,
    nis_hist: np.ndarray,
    rough_cols: np.ndarray,
    coupling: tuple,
    snap_steps: np.ndarray,
    snap_x: np.ndarray,
    snap_logw: np.ndarray,
    snap_cov: np.ndarray,
    out_mean: np.ndarray,
    out_std: np.ndarray,
    out_ess: np.ndarray,
    out_resampled: np.ndarray,
    out_reseed_nis: np.ndarray,
    rng: np.random.Generator,
    rec: tuple,
    smooth: tuple,
    fix_out: np.ndarray,
) -> int:
    """Run the filter over K prepared steps. Returns −1, or the index of the step at which
    every weight vanished (the particles are then left as they were after that step).

    ``options`` = (optimal, common_draw, outlier_release, monitor_limit, always, ess_min,
    scheme, rough_k, kernel, shrink_a), as :class:`ParticleFilterSettings` says (the last two
    from :meth:`ParticleFilterSettings.roughening_kernel`); ``nis_hist``
    the divergence monitor's last NIS values.

    ``rec`` — what the smoother's backward pass needs (:func:`pfnav.filters.particle_smoother.
    new_records`; arrays with no rows: nothing recorded) — the fixes' linear-part records of
    :func:`~pfnav.models.along_track.gnss_update_particles`, the shared covariance before
    each step's motion, and the ancestors of every resampling. ``smooth`` — on the replay
    after that pass (:func:`pfnav.filters.particle_smoother.smoothed_moments`; no rows: none)
    — the smoothing weights and Kalman corrections, from which the smoothed moments of each
    step are written beside the forward ones. ``fix_out`` (F, 2; or no rows) gets each fix's
    NIS and the factor its variance was used with (:func:`gnss_update_particles`)."""
    (dt, gamma, var_acc, use_acc, var_a_extra, fix_lo, fix_hi) = steps[:7]
    fix_t, fix_tau, fix_z, fix_var, fix_jump = steps[7:]
    (
        optimal,
        common_draw,
        outlier_release,
        monitor_limit,
        always,
        ess_min,
        scheme,
        rough_k,
        kernel,
        shrink_a,
    ) = options

    fx_p, fx_par, fx_g, fx_nu, fx_break, mo_p, res_slot, res_idx, res_n = rec
    record = mo_p.shape[0] > 0
    c_track = track_share(theta)
    k_steps = dt.size
    n_snap = snap_steps.size
    s = 0
    w = np.empty(x.shape[0])
    for k in range(k_steps):
        lo = fix_lo[k]
        hi = fix_hi[k]
        # one step of the model: the fix's weighing, then the motion, with the smoother's
        # records between the two
        out_reseed_nis[k] = gnss_update_particles(
            x,
            logw,
            cov,
            fix_t[lo:hi],
            fix_tau[lo:hi],
            fix_z[lo:hi],
            fix_var[lo:hi],
            fix_jump[lo:hi],
            gnss_state,
            theta,
            outlier_release,
            monitor_limit,
            nis_hist,
            rng,
            # (with nothing recorded these are empty: the slices are too)
            (fx_p[lo:hi], fx_par[lo:hi], fx_g[lo:hi], fx_nu[lo:hi], fx_break[lo:hi]),
            fix_out[lo:hi] if fix_out.shape[0] > 0 else fix_out,
        )
        if record:
            mo_p[k] = cov
            res_slot[k] = -1
        transition_particles(
            x,
            logw,
            cov,
            dt[k],
            var_a_extra[k],
            gamma[k],
            var_acc[k],
            use_acc[k],
            theta,
            optimal,
            common_draw,
            rng,
        )
        lse, ess = normalise_log_weights(logw, w)
        if not np.isfinite(lse):
            return k
        weighted_moments(x[:, :N_STATES], w, out_mean[k], out_std[k])
        # Kalman means: the spread of the means plus the shared covariance
        out_std[k, D] = math.sqrt(out_std[k, D] ** 2 + cov[CV_D, CV_D])
        out_std[k, V] = math.sqrt(out_std[k, V] ** 2 + cov[CV_V, CV_V])
        if out_mean.shape[1] > N_STATES:
            # the distance along the track: the particles' d + c·e, their spread plus the
            # shared covariance's share
            zm = z2 = 0.0
            for i in range(w.size):
                zi = x[i, D] + c_track * x[i, E_MEAN]
                zm += w[i] * zi
                z2 += w[i] * zi * zi
            zv = track_moments(
                0.0, 0.0, cov[CV_D, CV_D], cov[CV_E, CV_E], cov[CV_D, CV_E], c_track
            )[1]
            out_mean[k, N_STATES] = zm
            out_std[k, N_STATES] = math.sqrt(max(z2 - zm * zm, 0.0) + zv)
        out_ess[k] = ess
        if smooth[0].shape[0] > 0:
            smoothed_step(x, smooth, k)
        while s < n_snap and snap_steps[s] == k:
            snap_x[s] = x
            snap_logw[s] = logw
            snap_cov[s] = cov
            s += 1
        if always or ess < ess_min:
            # the weights from the normalised log-weights, as this filter has always resampled
            # them (so a run without roughening is the same run, bit for bit, as before #22)
            for i in range(w.size):
                w[i] = math.exp(logw[i])
            w /= w.sum()
            idx = resample_and_roughen(
                x,
                w,
                rough_cols,
                scheme,
                kernel,
                rough_k,
                shrink_a,
                coupling[0],
                coupling[1],
                coupling[2],
                rng,
            )
            logw[:] = -math.log(w.size)
            if record:
                res_slot[k] = res_n[0]
                res_idx[res_n[0]] = idx
                res_n[0] += 1
            out_resampled[k] = True
        else:
            out_resampled[k] = False
    return -1


# --- Python around the kernel ----------------------------------------------------------------
class ParticleFilter(SequentialFilter):
    """The along-track particle filter, fed one sample at a time (or a block of them).

    Parameters
    ----------
    model : AlongTrackModel
    settings : ParticleFilterSettings
    d0, v0 : float
        Prior means of position (m) and velocity (m/s) where the model's prior leaves them to
        the data (see :func:`~pfnav.filters.sequential.initial_guess`).
    smooth : bool
        Keep what the smoother needs (:mod:`pfnav.filters.particle_smoother`), so that
        :meth:`smoothed` can give every output so far given all the data.

    Attributes
    ----------
    reseeds : list of dict
        The divergence monitor's re-seeds so far: time (s) and the NIS that triggered each.

    Examples
    --------
    >>> pf = ParticleFilter(AlongTrackModel(), ParticleFilterSettings(particles=100))
    >>> pf.add_gnss(0.25, 0.1)           # a fix, along-track metres
    >>> est = pf.step(0.01, 0.03)         # an accelerometer sample, m/s²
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
        self.x, self.cov = model.initial_cloud(
            settings.particles, self.rng, self.d_mean, self.v_mean, settings.position
        )
        self.logw = np.full(settings.particles, -math.log(settings.particles))
        # per block: fix times, each fix's NIS and the variance factor it was used with
        self.fix_nis: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.smooth = bool(smooth)
        self._blocks: list[tuple] = []  # per block: its plan and the kernel's records
        self.reseeds: list[dict] = []
        self.nis_hist = np.zeros((3, settings.monitor_fixes))
        # the run's NIS sum is χ² with M degrees of freedom while the cloud is with the fixes
        self.monitor_limit = (
            float(chdtri(settings.monitor_fixes, settings.monitor_false_alarm))
            if settings.monitor_fixes
            else math.inf
        )
        # the smoother replays the filter from here, with the same random stream
        self._start = self._state() if self.smooth else None

    def _state(self) -> tuple:
        """A copy of everything the kernel changes (the random stream's state included)."""
        return (
            self.x.copy(),
            self.logw.copy(),
            self.cov.copy(),
            self.gnss_state.copy(),
            self.nis_hist.copy(),
            self.rng.bit_generator.state,
        )

    def _options(self) -> tuple:
        s = self.settings
        return (
            s.proposal == "optimal",
            s.acceleration_draws == "common",
            s.outlier_release,
            self.monitor_limit,
            s.resample == "always",
            s.ess_threshold * s.particles,
            RESAMPLER_CODES[s.resampler],
            s.roughening,
            *s.roughening_kernel(),
        )

    def _run(self, plan: StepPlan) -> FilterResult:
        s = self.settings
        k = plan.t.size
        n = s.particles
        ns = plan.snap_steps.size
        snap_x = np.empty((ns, n, N_COLUMNS))
        snap_logw = np.empty((ns, n))
        snap_cov = np.empty((ns, 3, 3))
        mean = np.empty((k, N_OUT))
        std = np.empty((k, N_OUT))
        ess = np.empty(k)
        resampled = np.zeros(k, dtype=np.bool_)
        reseed_nis = np.empty(k)
        rec = new_records(k, plan.fix_t.size, n) if self.smooth else new_records(0, 0, n)
        fix_out = np.full((plan.fix_t.size, 2), np.nan)
        status = pf_steps(
            self.x,
            self.logw,
            self.cov,
            plan.kernel_args(),
            self.gnss_state,
            self.theta,
            self._options(),
            self.nis_hist,
            np.array(SAMPLED_COLUMNS[s.position], dtype=np.int64),
            ROUGHEN_COUPLING,
            plan.snap_steps,
            snap_x,
            snap_logw,
            snap_cov,
            mean,
            std,
            ess,
            resampled,
            reseed_nis,
            self.rng,
            rec,
            no_smoothing(n),
            fix_out,
        )
        self.fix_nis.append((plan.fix_t.copy(), fix_out[:, 0].copy(), fix_out[:, 1].copy()))
        if status >= 0:
            raise FilterDegeneracyError(
                f"every particle weight vanished at t = {plan.t[status]:.3f} s "
                "(a measurement far outside the cloud, or a NaN in the input)"
            )
        if self.smooth:
            used = int(rec[8][0])  # release the resampling rows never touched
            self._blocks.append((plan, (*rec[:7], rec[7][:used].copy())))
        hit = np.flatnonzero(np.isfinite(reseed_nis))
        # a negative sum: a run of gross fixes on one track re-seeded the cloud
        gross = f"{GROSS_CONFIRM} gross fixes in a row on one track"
        new = [
            {
                "t_s": float(plan.t[i]),
                "reason": f"{s.monitor_fixes} fixes implausible under the cloud"
                if reseed_nis[i] >= 0
                else gross,
                "nis_sum": float(abs(reseed_nis[i])),
            }
            for i in hit
        ]
        self.reseeds.extend(new)
        if s.position == "marginalised":
            # each particle's position is a Gaussian: the posterior is a mixture
            mix = {
                float(st): (
                    np.exp(snap_logw[i]),
                    snap_x[i, :, D].copy(),
                    np.full(n, math.sqrt(snap_cov[i, CV_D, CV_D])),
                )
                for i, st in enumerate(plan.snap_t)
            }
            return FilterResult.from_outputs(
                plan.t, mean, std, ess, resampled, snapshot_mixtures=mix
            )
        snaps = {
            float(st): (snap_x[i, :, :N_STATES], np.exp(snap_logw[i]))
            for i, st in enumerate(plan.snap_t)
        }
        return FilterResult.from_outputs(plan.t, mean, std, ess, resampled, snaps)

    def smoothed(self) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed means and standard deviations (K, 5) of every output so far, each
        given all the data (:mod:`pfnav.filters.particle_smoother`: the backward pass over
        the records, then the forward filter replayed from its start with the same random
        stream). Needs ``smooth=True``. Memory: per fix about 5·N numbers, per IMU sample a
        few 3×3 matrices (an hour at 100 Hz with 5 Hz fixes and N = 100: about 100 MB)."""
        if not self.smooth:
            raise ValueError("the filter was not built with smooth=True")
        n = self.settings.particles
        if not self._blocks:
            return np.empty((0, N_STATES)), np.empty((0, N_STATES))
        recs = [b[1] for b in self._blocks]
        plans = [b[0] for b in self._blocks]
        fx = [np.concatenate([r[i] for r in recs]) for i in range(5)]
        mo_p = np.concatenate([r[5] for r in recs])
        res_idx = np.concatenate([r[7] for r in recs])
        offsets = np.cumsum([0] + [r[7].shape[0] for r in recs[:-1]])
        res_slot = np.concatenate(
            [np.where(r[6] >= 0, r[6] + o, -1) for r, o in zip(recs, offsets, strict=True)]
        )
        dt = np.concatenate([pl.dt for pl in plans])
        per_step = np.concatenate([pl.fix_hi - pl.fix_lo for pl in plans]).astype(np.int64)
        k = dt.size
        n_anchor = 1 + fx[0].shape[0] + res_idx.shape[0]
        psi = np.empty((k, 3, 3))
        anchor = np.empty(k, dtype=np.int64)
        var = np.empty((k, 3))
        anc_w = np.empty((n_anchor, n))
        anc_d = np.empty((n_anchor, n, 3))
        w_end = np.exp(self.logw - self.logw.max())
        pf_backward(
            *fx, mo_p, dt, per_step, res_slot, res_idx, self.theta, w_end / w_end.sum(),
            self.cov, psi, anchor, var, anc_w, anc_d,
        )  # fmt: skip
        # the replay: the same kernel from the same start, writing the smoothed moments
        x, logw, cov, gnss_state, nis_hist, rng_state = (
            c.copy() if isinstance(c, np.ndarray) else c for c in self._start
        )
        rng = np.random.default_rng()
        rng.bit_generator.state = rng_state
        sm_mean = np.empty((k, N_STATES))
        sm_std = np.empty((k, N_STATES))
        s = self.settings
        k0 = 0
        for pl in plans:
            kb = pl.t.size
            sl = slice(k0, k0 + kb)
            pf_steps(
                x, logw, cov, pl.kernel_args(), gnss_state, self.theta, self._options(),
                nis_hist, np.array(SAMPLED_COLUMNS[s.position], dtype=np.int64),
                ROUGHEN_COUPLING, np.empty(0, dtype=np.int64), np.empty((0, n, N_COLUMNS)),
                np.empty((0, n)), np.empty((0, 3, 3)), np.empty((kb, N_STATES)),
                np.empty((kb, N_STATES)), np.empty(kb), np.zeros(kb, dtype=np.bool_),
                np.empty(kb), rng, new_records(0, 0, n),
                (psi[sl], anchor[sl], var[sl], anc_w, anc_d, sm_mean[sl], sm_std[sl]),
                np.empty((0, 2)),
            )  # fmt: skip
            k0 += kb
        return sm_mean, sm_std


def run_filter(
    filt: SequentialFilter,
    imu_t: np.ndarray,
    acc: np.ndarray,
    gnss_t: np.ndarray,
    gnss_d: np.ndarray,
    gnss_var: np.ndarray | None = None,
    snapshot_times: tuple[float, ...] = (),
    label: str = "along-track filter",
    gnss_jump: np.ndarray | None = None,
) -> FilterResult:
    """Batch run of any along-track filter over whole arrays (IMU times s, forward specific
    force m/s², GNSS times s, along-track positions m, optional white variances m² and gap
    variances m², :meth:`SequentialFilter.process`). Where a
    progress bar is showing (:mod:`pfnav.progress`) the log goes in blocks, each fix and
    snapshot with the block whose samples use it, so the result is the whole run's."""
    imu_t = np.asarray(imu_t, dtype=float)
    acc = np.asarray(acc, dtype=float)
    gnss_t = np.asarray(gnss_t, dtype=float)
    gnss_d = np.asarray(gnss_d, dtype=float)
    if gnss_var is None:
        gnss_var = np.full(gnss_t.size, filt.model.gnss_sigma_m**2)
    gnss_var = np.asarray(gnss_var, dtype=float)
    jump = np.zeros(gnss_t.size) if gnss_jump is None else np.asarray(gnss_jump, dtype=float)
    n = imu_t.size
    if not progress.active() or n <= 2 * PROGRESS_BLOCK:
        return filt.process(imu_t, acc, gnss_t, gnss_d, gnss_var, snapshot_times, jump)
    snaps = np.asarray(sorted(snapshot_times), dtype=float)
    snap_at = np.searchsorted(imu_t, snaps, side="left")  # the sample that takes each
    edges = np.unique(np.r_[np.arange(0, n, PROGRESS_BLOCK), n])
    parts = []
    with progress.task(label, n) as done:
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            t_lo = -np.inf if a == 0 else imu_t[a - 1]
            # a fix is used at the first sample at or after it: after the block before's last
            # sample and up to this block's last (the last block: every later fix, to wait)
            sel = (gnss_t > t_lo) & ((gnss_t <= imu_t[b - 1]) | (b == n))
            snap = tuple(snaps[(snap_at >= a) & (snap_at < b)])
            parts.append(
                filt.process(
                    imu_t[a:b], acc[a:b], gnss_t[sel], gnss_d[sel], gnss_var[sel], snap, jump[sel]
                )
            )
            done(b)
    return _joined(parts)


PROGRESS_BLOCK = 20_000  # IMU samples per block when a progress bar is showing


def _joined(parts: list[FilterResult]) -> FilterResult:
    """Consecutive blocks' results as one run's."""
    res = FilterResult(
        **{f: np.concatenate([getattr(r, f) for r in parts]) for f in FilterResult.PER_SAMPLE}
    )
    for r in parts:
        res.snapshots.update(r.snapshots)
        res.snapshot_mixtures.update(r.snapshot_mixtures)
    res.runtime_s = sum(r.runtime_s for r in parts)
    res.gated = sum(r.gated for r in parts)  # per block
    res.negative_pivots = parts[-1].negative_pivots  # counted over the run so far
    return res


def warm_up(make_filter) -> None:
    """Compile (or load from numba's cache) a filter's kernels with a tiny run, so that a
    timing of the real run measures filtering, not compilation. ``make_filter`` builds a
    filter of the kind to warm up."""
    t = np.array([0.0, 0.01, 0.02])
    fixes = np.array([0.005, 0.015])
    run_filter(make_filter(), t, np.zeros(3), fixes, np.zeros(2), snapshot_times=(0.01,))


def run_particle_filter(
    model: AlongTrackModel,
    settings: ParticleFilterSettings,
    imu_t: np.ndarray,
    acc: np.ndarray,
    gnss_t: np.ndarray,
    gnss_d: np.ndarray,
    gnss_var: np.ndarray | None = None,
    snapshot_times: tuple[float, ...] = (),
) -> FilterResult:
    """Batch particle filter over whole arrays, its prior means of (d, v) from the fixes."""
    d0, v0 = initial_guess(np.asarray(gnss_t, dtype=float), np.asarray(gnss_d, dtype=float))
    pf = ParticleFilter(model, settings, d0=d0, v0=v0)
    return run_filter(pf, imu_t, acc, gnss_t, gnss_d, gnss_var, snapshot_times)
