"""Sequential importance resampling over the along-track model, batch and online.

The algorithm (Gordon et al. 1993; Arulampalam et al. 2002) knows nothing of navigation: the
model's :func:`~pfnav.models.along_track.propagate_particles` moves and weighs the particles;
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

from pfnav.filters.resampling import RESAMPLER_CODES, draw_ancestors
from pfnav.filters.sequential import (
    FilterResult,
    SequentialFilter,
    StepPlan,
    initial_guess,
)
from pfnav.models.along_track import (
    N_COLUMNS,
    N_STATES,
    ROUGHEN_COUPLING,
    AlongTrackModel,
    propagate_particles,
)

PROPOSALS: tuple[str, ...] = ("optimal", "prior")
RESAMPLE_MODES: tuple[str, ...] = ("always", "ess")


class FilterDegeneracyError(RuntimeError):
    """Every particle's weight is zero or not a number: the filter cannot go on."""


@dataclass(frozen=True)
class ParticleFilterSettings:
    """How the particle filter runs (the model says what is estimated).

    Parameters
    ----------
    particles : int
        Number of particles N (≥ 1).
    proposal : {"optimal", "prior"}
        "optimal": the locally optimal proposal for the acceleration; "prior": the paper's
        bootstrap filter (eq. 12).
    acceleration_draws : {"common", "independent"}
        With the optimal proposal: one acceleration innovation shared by all particles per
        sample (common random numbers, see :func:`~pfnav.models.along_track.propagate_particles`)
        or one per particle.
    outlier_release : int
        With a heavy-tailed GNSS likelihood: after this many fixes in a row that the cloud
        reads as outliers, the next is forced in (see
        :func:`~pfnav.models.along_track.propagate_particles`).
    resampler : {"systematic", "stratified", "multinomial", "residual"}
    resample : {"always", "ess"}
        Resample at every step (the paper) or when ESS < ``ess_threshold``·N.
    ess_threshold : float
        Fraction of N, in (0, 1].
    roughening : float
        Gordon's K: after resampling each dimension j is jittered with σ_j = K·E_j·N^(−1/5),
        E_j the range (max − min) of the resampled particles in that dimension. 0 disables.
    roughening_preserve_variance : bool
        Shrink the copies towards their mean so roughening leaves each dimension's variance
        unchanged (see :func:`resample_and_roughen`); False is Gordon's original.
    seed : int
        Seed of the filter's random stream.
    """

    particles: int = 100
    proposal: str = "optimal"
    acceleration_draws: str = "common"
    outlier_release: int = 8
    resampler: str = "systematic"
    resample: str = "ess"
    ess_threshold: float = 0.5
    roughening: float = 0.2
    roughening_preserve_variance: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if self.particles < 1:
            raise ValueError(f"particles must be at least 1, got {self.particles}")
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
def resample_and_roughen(
    x: np.ndarray,
    n_rough: int,
    logw: np.ndarray,
    scheme: int,
    rough_k: float,
    preserve_variance: bool,
    couple_src: int,
    couple_dst: int,
    couple_gain: float,
    rng: np.random.Generator,
) -> None:
    """Resample the rows of ``x`` in place by their normalised log-weights, reset the weights
    to 1/N, and roughen the first ``n_rough`` columns (the states; later columns are
    sufficient statistics that travel with their particle) as Gordon et al. (1993):
    σ_j = K·E_j·N^(−1/d), E_j the range of column j, d = ``n_rough``. The jitter of column
    ``couple_src`` is also added, times ``couple_gain``, to column ``couple_dst`` (the model's
    ``ROUGHEN_COUPLING``: a state and the sufficient statistic that must move with it).

    Plain roughening adds (K·E_j·N^(−1/d))² of variance at every resampling; in a dimension the
    data do not constrain the range then grows geometrically when resampling is frequent. With
    ``preserve_variance`` the copies are first pulled towards their mean so that, jittered, they
    have the weighted variance of the cloud before resampling (the kernel shrinkage of Liu &
    West 2001): no growth, but on this model a lower coverage (see the README's measurements)."""
    n = x.shape[0]
    m = n_rough
    w = np.empty(n)
    for i in range(n):
        w[i] = math.exp(logw[i])
    w /= w.sum()
    # the posterior's variance per state before resampling: what roughening may restore
    var_pre = np.zeros(n_rough)
    for j in range(n_rough):
        mu_j = 0.0
        for i in range(n):
            mu_j += w[i] * x[i, j]
        for i in range(n):
            var_pre[j] += w[i] * (x[i, j] - mu_j) ** 2
    idx = draw_ancestors(scheme, w, rng)
    xs = x[idx].copy()
    x[:, :] = xs
    logw[:] = -math.log(n)
    if rough_k > 0.0 and n > 1:
        scale = rough_k * n ** (-1.0 / m)
        for j in range(m):
            lo = x[0, j]
            hi = x[0, j]
            mu = 0.0
            for i in range(n):
                xij = x[i, j]
                mu += xij
                if xij < lo:
                    lo = xij
                elif xij > hi:
                    hi = xij
            mu /= n
            sig = scale * (hi - lo)
            if sig <= 0.0:
                continue
            shrink = 1.0
            if preserve_variance:
                var = 0.0
                for i in range(n):
                    var += (x[i, j] - mu) ** 2
                var /= n
                # pull the copies towards their mean just enough that, jittered, they have the
                # weighted variance the cloud had before resampling: a² var + σ² = var_pre
                # (the kernel shrinkage of Liu & West 2001, against the pre-resampling moments)
                target = var_pre[j]
                if sig * sig >= target or var <= 0.0:
                    sig = math.sqrt(target)
                    shrink = 0.0
                else:
                    shrink = math.sqrt((target - sig * sig) / var)
            for i in range(n):
                new = mu + shrink * (x[i, j] - mu) + sig * rng.standard_normal()
                if j == couple_src:
                    x[i, couple_dst] += couple_gain * (new - x[i, j])
                x[i, j] = new


@njit(cache=True)
def pf_steps(
    x: np.ndarray,
    logw: np.ndarray,
    steps: tuple,
    gnss_state: np.ndarray,
    theta: np.ndarray,
    optimal: bool,
    common_draw: bool,
    outlier_release: int,
    always: bool,
    ess_min: float,
    scheme: int,
    rough_k: float,
    preserve_variance: bool,
    coupling: tuple,
    snap_steps: np.ndarray,
    snap_x: np.ndarray,
    snap_logw: np.ndarray,
    out_mean: np.ndarray,
    out_std: np.ndarray,
    out_ess: np.ndarray,
    out_resampled: np.ndarray,
    rng: np.random.Generator,
) -> int:
    """Run the filter over K prepared steps. Returns −1, or the index of the step at which
    every weight vanished (the particles are then left as they were after that step)."""
    dt, gamma, var_acc, use_acc, var_a_extra, fix_lo, fix_hi, fix_t, fix_tau, fix_z, fix_var = steps

    k_steps = dt.size
    n_snap = snap_steps.size
    s = 0
    w = np.empty(x.shape[0])
    for k in range(k_steps):
        lo = fix_lo[k]
        hi = fix_hi[k]
        propagate_particles(
            x,
            logw,
            dt[k],
            var_a_extra[k],
            gamma[k],
            var_acc[k],
            use_acc[k],
            fix_t[lo:hi],
            fix_tau[lo:hi],
            fix_z[lo:hi],
            fix_var[lo:hi],
            gnss_state,
            theta,
            optimal,
            common_draw,
            outlier_release,
            rng,
        )
        lse, ess = normalise_log_weights(logw, w)
        if not np.isfinite(lse):
            return k
        weighted_moments(x[:, :N_STATES], w, out_mean[k], out_std[k])
        out_ess[k] = ess
        while s < n_snap and snap_steps[s] == k:
            snap_x[s] = x
            snap_logw[s] = logw
            s += 1
        if always or ess < ess_min:
            resample_and_roughen(
                x,
                N_STATES,
                logw,
                scheme,
                rough_k,
                preserve_variance,
                coupling[0],
                coupling[1],
                coupling[2],
                rng,
            )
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
    ) -> None:
        super().__init__(model, d0, v0)
        self.settings = settings
        self.rng = np.random.default_rng(settings.seed)
        self.x = model.sample_prior(settings.particles, self.rng, self.d_mean, self.v_mean)
        self.logw = np.full(settings.particles, -math.log(settings.particles))

    def _run(self, plan: StepPlan) -> FilterResult:
        s = self.settings
        k = plan.t.size
        n = s.particles
        snap_x = np.empty((plan.snap_steps.size, n, N_COLUMNS))
        snap_logw = np.empty((plan.snap_steps.size, n))
        mean = np.empty((k, N_STATES))
        std = np.empty((k, N_STATES))
        ess = np.empty(k)
        resampled = np.zeros(k, dtype=np.bool_)
        status = pf_steps(
            self.x,
            self.logw,
            plan.kernel_args(),
            self.gnss_state,
            self.theta,
            s.proposal == "optimal",
            s.acceleration_draws == "common",
            s.outlier_release,
            s.resample == "always",
            s.ess_threshold * n,
            RESAMPLER_CODES[s.resampler],
            s.roughening,
            s.roughening_preserve_variance,
            ROUGHEN_COUPLING,
            plan.snap_steps,
            snap_x,
            snap_logw,
            mean,
            std,
            ess,
            resampled,
            self.rng,
        )
        if status >= 0:
            raise FilterDegeneracyError(
                f"every particle weight vanished at t = {plan.t[status]:.3f} s "
                "(a measurement far outside the cloud, or a NaN in the input)"
            )
        snaps = {
            float(st): (snap_x[i, :, :N_STATES], np.exp(snap_logw[i]))
            for i, st in enumerate(plan.snap_t)
        }
        return FilterResult(plan.t, mean, std, ess, resampled, snaps)


def run_filter(
    filt: SequentialFilter,
    imu_t: np.ndarray,
    acc: np.ndarray,
    gnss_t: np.ndarray,
    gnss_d: np.ndarray,
    gnss_var: np.ndarray | None = None,
    snapshot_times: tuple[float, ...] = (),
) -> FilterResult:
    """Batch run of any along-track filter over whole arrays (IMU times s, forward specific
    force m/s², GNSS times s, along-track positions m, optional white variances m²)."""
    gnss_t = np.asarray(gnss_t, dtype=float)
    if gnss_var is None:
        gnss_var = np.full(gnss_t.size, filt.model.gnss_sigma_m**2)
    return filt.process(
        np.asarray(imu_t, dtype=float),
        np.asarray(acc, dtype=float),
        gnss_t,
        np.asarray(gnss_d, dtype=float),
        np.asarray(gnss_var, dtype=float),
        snapshot_times,
    )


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
