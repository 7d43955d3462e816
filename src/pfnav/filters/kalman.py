"""Extended and unscented Kalman filters on the along-track model, compiled.

The filters take every equation from :mod:`pfnav.models.along_track` (``kalman_transition``,
``acc_mean``, ``acc_jacobian_row``, ``gnss_jacobian_row``, ``gnss_error_step``); what is theirs
is only how a Gaussian is carried through them. The state is the model's five plus the GNSS
Gauss–Markov error ``e`` (index 5), which the particle filter marginalises per particle and the
Kalman filters carry as a state, moving it only at fixes exactly as the model does::

    X = [d, v, a, b, S, e]

- EKF: the accelerometer's ``(1 + S)·a + b`` linearised at the prediction.
- UKF: the same measurement through the unscented transform (Wan & van der Merwe: α = 1,
  β = 2, κ = 0; 2n + 1 sigma points). The transition is linear, so both predict exactly.

The scale factor is kept in its prior's support (the interval widened by 4 σ of its
Gauss–Markov part) by estimate projection (Simon & Chia 2002): when an update leaves it
outside, the whole estimate moves to the Gaussian's conditional mean given S on the bound, so
the bias (and everything else correlated with S) moves with it. On a real car the linearised
filters read road grade and turns into S and, once there, amplify it: on drive0708 S runs to
−0.9 unconstrained; clipping S alone left the bias holding what S had absorbed (RMSE 13.6 m,
2.6× the RBPF's); the projection gives 5.8 m, 1.11×.

GNSS updates are linear. A gross fix (its normalised innovation squared alone above the
divergence monitor's limit, 35.9 ≈ 6σ by default) is rejected and counted, and a run of
``GROSS_CONFIRM`` of them on one track re-initialises the position on that track
(:func:`kalman_reseed`, listed in ``reseeds``): the rule of every 1-D filter,
:func:`pfnav.models.along_track.judge_fix`. With ``gate > 0`` a fix whose normalised
innovation squared exceeds ``gate`` is rejected and counted besides (the Kalman filters' older
answer to GNSS outliers, where the particle filters use a heavy-tailed likelihood).
The EKF's covariance updates (GNSS fixes, and the accelerometer's linearised row) use the
Joseph form ``(I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ`` (:func:`kf_scalar_update`), which stays
symmetric and positive semi-definite with the accelerometer's tiny noise at 100 Hz. The UKF's
accelerometer update is the unscented form ``P − k P_yy kᵀ`` (its fixes are linear and take
the Joseph form); its sigma points' factorisation counts any negative pivot it meets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.filters.sequential import FilterResult, SequentialFilter, StepPlan
from pfnav.models.along_track import (
    FIX_REJECTED,
    FIX_RELEASED,
    GROSS_CONFIRM,
    GS_RESEEDS,
    GS_RUN_SUMS,
    N_OUT,
    N_STATES,
    TH_GNSS_GM_SIGMA,
    TH_PRIOR_V_SIGMA,
    TH_S_MAX,
    TH_S_MIN,
    A,
    AlongTrackModel,
    B,
    D,
    S,
    V,
    acc_jacobian_row,
    acc_mean,
    gnss_error_step,
    gnss_fix_variance,
    gnss_jacobian_row,
    gnss_sigma_scale,
    judge_fix,
    kalman_transition,
    track_moments,
    track_share,
)

E = 5  # the GNSS Gauss–Markov error in the Kalman state
N_KF = 6
KINDS = ("ekf", "ukf")
# the reason a re-seed by a run of gross fixes is listed under (as the particle filter's)
GROSS_REASON = f"{GROSS_CONFIRM} gross fixes in a row on one track"


def gross_nis_limit(monitor_fixes: int = 5, false_alarm: float = 1e-6) -> float:
    """The NIS above which one fix is gross: the divergence monitor's limit, the χ² point
    of ``monitor_fixes`` degrees of freedom exceeded with probability ``false_alarm`` (the
    particle filter's, :class:`~pfnav.filters.particle.ParticleFilter`); ``inf`` (no fix is
    gross) with the monitor off."""
    from scipy.stats import chi2

    return float(chi2.isf(false_alarm, monitor_fixes)) if monitor_fixes else math.inf


@njit(cache=True)
def kalman_reseed(x: np.ndarray, p: np.ndarray, tau: float, z: float, r: float, theta) -> None:
    """Re-initialise a lost filter's position on a fix, in place (the release of a run of
    gross fixes on one track): the GNSS error restarted from its prior (mean 0, σ the
    Gauss–Markov part's), the velocity's variance widened to at least the prior's (its
    covariances dropped: the track the filter followed is in doubt), and the position taken
    from the fix alone, d = z − τ·v − ½τ²·a − e − w with w ~ N(0, ``r``) the fix's white
    error [m²] — exactly the posterior of a flat prior on d given this fix (the fix is used
    up: it is not applied again). The other states (acceleration, the sensor's errors) keep
    what the accelerometer taught them."""
    n = x.size
    var_v = max(p[V, V], theta[TH_PRIOR_V_SIGMA] ** 2)
    for m in range(n):
        for row in (D, V, E):
            p[row, m] = 0.0
            p[m, row] = 0.0
    p[V, V] = var_v
    p[E, E] = theta[TH_GNSS_GM_SIGMA] ** 2
    x[E] = 0.0
    g = np.zeros(n)  # d = z + g·x − w
    g[V] = -tau
    g[A] = -0.5 * tau * tau
    g[E] = -1.0
    d = z
    for m in range(n):
        d += g[m] * x[m]
    x[D] = d
    pg = p @ g
    var_d = r
    for m in range(n):
        var_d += g[m] * pg[m]
    for m in range(n):
        p[D, m] = pg[m]
        p[m, D] = pg[m]
    p[D, D] = var_d


@njit(cache=True)
def kf_scalar_update(x: np.ndarray, p: np.ndarray, h: np.ndarray, r: float, nu: float) -> None:
    """Update (x, P) in place with a scalar measurement of row ``h``, noise variance ``r``
    and innovation ``nu`` (Joseph form)."""
    n = x.size
    ph = np.zeros(n)
    for i in range(n):
        for j in range(n):
            ph[i] += p[i, j] * h[j]
    s = r
    for i in range(n):
        s += h[i] * ph[i]
    k = ph / s
    for i in range(n):
        x[i] += k[i] * nu
    # P ← (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ
    a = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            a[i, j] = (1.0 if i == j else 0.0) - k[i] * h[j]
    ap = np.zeros((n, n))
    for i in range(n):
        for m in range(n):
            if a[i, m] != 0.0:
                for j in range(n):
                    ap[i, j] += a[i, m] * p[m, j]
    for i in range(n):
        for j in range(i + 1):
            acc = r * k[i] * k[j]
            for m in range(n):
                acc += ap[i, m] * a[j, m]
            p[i, j] = acc
            p[j, i] = acc


@njit(cache=True)
def kf_predict(x: np.ndarray, p: np.ndarray, f: np.ndarray, q: np.ndarray) -> None:
    """x ← F x, P ← F P Fᵀ + Q, in place."""
    n = x.size
    xn = np.zeros(n)
    for i in range(n):
        for j in range(n):
            xn[i] += f[i, j] * x[j]
    fp = np.zeros((n, n))
    for i in range(n):
        for m in range(n):
            if f[i, m] != 0.0:
                for j in range(n):
                    fp[i, j] += f[i, m] * p[m, j]
    for i in range(n):
        x[i] = xn[i]
        for j in range(i + 1):
            acc = q[i, j]
            for m in range(n):
                acc += fp[i, m] * f[j, m]
            p[i, j] = acc
            p[j, i] = acc


@njit(cache=True)
def gnss_error_predict(x: np.ndarray, p: np.ndarray, beta: float, drive: float) -> None:
    """Move the GNSS error (index ``E``) to the next fix: e ← β e + drive·w."""
    x[E] *= beta
    for j in range(x.size):
        p[E, j] *= beta
        p[j, E] *= beta
    p[E, E] += drive * drive


@njit(cache=True)
def project_scale(x: np.ndarray, p: np.ndarray, lo: float, hi: float) -> None:
    """Move the estimate onto lo ≤ S ≤ hi, in place: where S is outside, every state to its
    conditional mean given S on the nearer bound, x ← x + P[:, S]·(bound − S)/P[S, S]
    (Simon & Chia 2002, estimate projection with the covariance as the weight). P is kept: the
    bound is a support, not a measurement, and S must stay free to leave it."""
    target = min(max(x[S], lo), hi)
    if target == x[S] or p[S, S] <= 0.0:
        return
    shift = (target - x[S]) / p[S, S]
    for i in range(x.size):
        x[i] += p[i, S] * shift
    x[S] = target


@njit(cache=True)
def chol_psd(a: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a positive semi-definite matrix; a direction without variance
    (a zero pivot, e.g. a state held fixed) gets a zero column instead of a failure. A pivot
    clearly below zero means ``a`` is not positive semi-definite: it gets a zero column too,
    and is counted in ``flags[0]`` (the run reports it; it should stay 0)."""
    n = a.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        acc = a[j, j]
        for m in range(j):
            acc -= low[j, m] ** 2
        if acc <= 1e-300:
            if acc < -1e-9 * max(abs(a[j, j]), 1e-300):
                flags[0] += 1
            continue
        low[j, j] = math.sqrt(acc)
        for r in range(j + 1, n):
            v = a[r, j]
            for m in range(j):
                v -= low[r, m] * low[j, m]
            low[r, j] = v / low[j, j]
    return low


@njit(cache=True)
def ukf_acc_update(x: np.ndarray, p: np.ndarray, gamma: float, r: float, flags: np.ndarray) -> None:
    """Unscented update with the accelerometer γ = (1 + S)·a + b + η (α = 1, β = 2, κ = 0);
    ``flags[0]`` counts negative pivots of P's factorisation (:func:`chol_psd`)."""
    n = x.size
    low = chol_psd(p, flags)
    c = math.sqrt(n)  # √(n + λ), λ = α²(n + κ) − n = 0
    n_sig = 2 * n + 1
    chi = np.empty((n_sig, n))
    for j in range(n):
        chi[0, j] = x[j]
    for i in range(n):
        for j in range(n):
            chi[1 + i, j] = x[j] + c * low[j, i]
            chi[1 + n + i, j] = x[j] - c * low[j, i]
    wm = np.full(n_sig, 1.0 / (2.0 * n))
    wc = wm.copy()
    wm[0] = 0.0
    wc[0] = 2.0  # λ/(n + λ) + (1 − α² + β)
    y = np.empty(n_sig)
    y_mean = 0.0
    for i in range(n_sig):
        y[i] = acc_mean(chi[i, A], chi[i, B], chi[i, S])
        y_mean += wm[i] * y[i]
    pyy = r
    pxy = np.zeros(n)
    for i in range(n_sig):
        dy = y[i] - y_mean
        pyy += wc[i] * dy * dy
        for j in range(n):
            pxy[j] += wc[i] * (chi[i, j] - x[j]) * dy
    k = pxy / pyy
    nu = gamma - y_mean
    for i in range(n):
        x[i] += k[i] * nu
    for i in range(n):
        for j in range(i + 1):
            v = p[i, j] - k[i] * pyy * k[j]
            p[i, j] = v
            p[j, i] = v


@njit(cache=True)
def _pin_scale(x: np.ndarray, p: np.ndarray, s: float) -> None:
    """S known: its value set, its variance and covariances zero."""
    x[S] = s
    for m in range(x.size):
        p[S, m] = 0.0
        p[m, S] = 0.0


@njit(cache=True)
def _record(x, p, kind, a, b, k, rec_x, rec_p, rec_par, rec_step, rec_n) -> None:
    i = rec_n[0]
    rec_x[i] = x
    rec_p[i] = p
    rec_par[i, 0], rec_par[i, 1], rec_par[i, 2] = kind, a, b
    rec_step[i] = k
    rec_n[0] = i + 1


@njit(cache=True)
def prediction_matrices(x: np.ndarray, par: np.ndarray, theta: np.ndarray, f, q) -> None:
    """F and Q of a recorded prediction (:func:`kalman_steps`) from the state before it: the
    GNSS error's move between fixes, or the motion over a step (whose Q depends on S)."""
    n = x.size
    for i in range(n):
        for j in range(n):
            f[i, j] = 1.0 if i == j else 0.0
            q[i, j] = 0.0
    if par[0] == 0.0:
        f[E, E] = par[1]
        q[E, E] = par[2] * par[2]
    else:
        kalman_transition(par[1], theta, x[S], par[2], f, q)
        f[E, E] = 1.0


@njit(cache=True)
def rts_backward(
    rec_x: np.ndarray,
    rec_p: np.ndarray,
    rec_par: np.ndarray,
    theta: np.ndarray,
    x_end: np.ndarray,
    p_end: np.ndarray,
    sm_x: np.ndarray,
    sm_var: np.ndarray,
    sm_cde: np.ndarray,
) -> None:
    """The Rauch–Tung–Striebel pass over the recorded predictions, last to first: the
    smoothed state before prediction i is x⁺ + C (xˢ − x⁻), its covariance P⁺ + C (Pˢ − P⁻) Cᵀ,
    C = P⁺ Fᵀ (P⁻)⁺ (a pseudo-inverse: a state held fixed has no variance), where xˢ, Pˢ are
    the smoothed state after it — the one before the next prediction, the updates between
    them changing no time. Fills ``sm_x``, ``sm_var`` (the diagonal) and ``sm_cde`` (the
    covariance of d and the GNSS error, for the distance along the track) per record. A re-seed
    (record kind 2) cuts the chain: the filter threw its past away there, so nothing after it
    informs the states before it (their smoothed state starts from the filtered one)."""
    n = x_end.size
    xs = x_end.copy()
    ps = p_end.copy()
    f = np.zeros((n, n))
    q = np.zeros((n, n))
    for i in range(rec_x.shape[0] - 1, -1, -1):
        xp = rec_x[i]
        pp = rec_p[i]
        if rec_par[i, 0] == 2.0:
            xs = xp.copy()
            ps = pp.copy()
            sm_x[i] = xs
            for j in range(n):
                sm_var[i, j] = max(ps[j, j], 0.0)
            sm_cde[i] = ps[D, E]
            continue
        prediction_matrices(xp, rec_par[i], theta, f, q)
        x_minus = f @ xp
        p_minus = f @ pp @ f.T + q
        c = pp @ f.T @ np.linalg.pinv(p_minus)
        xs = xp + c @ (xs - x_minus)
        ps = pp + c @ (ps - p_minus) @ c.T
        ps = 0.5 * (ps + ps.T)
        project_scale(xs, ps, theta[TH_S_MIN], theta[TH_S_MAX])
        sm_x[i] = xs
        for j in range(n):
            sm_var[i, j] = max(ps[j, j], 0.0)
        sm_cde[i] = ps[D, E]


@njit(cache=True)
def kalman_steps(
    x: np.ndarray,
    p: np.ndarray,
    steps: tuple,
    gnss_state: np.ndarray,
    theta: np.ndarray,
    unscented: bool,
    gate: float,
    gate_release: int,
    gate_run: np.ndarray,
    gross_limit: float,
    out_mean: np.ndarray,
    out_std: np.ndarray,
    flags: np.ndarray,
    rec_x: np.ndarray,
    rec_p: np.ndarray,
    rec_par: np.ndarray,
    rec_step: np.ndarray,
    rec_n: np.ndarray,
    s_path: np.ndarray,
    fix_take: np.ndarray,
    out_reseed: np.ndarray,
    fix_nis: np.ndarray,
    fix_lam: np.ndarray,
) -> int:
    """Run an EKF (or UKF) over K prepared steps; returns the number of gated fixes.

    After ``gate_release`` fixes in a row have been rejected the next is taken whatever its
    innovation (``gate_run[0]`` carries the count between calls): a filter that has drifted
    away would otherwise reject every good fix for ever.

    Gross fixes (:func:`pfnav.models.along_track.judge_fix` with ``gross_limit``): rejected
    and counted in ``gnss_state``; the last of a run on one track re-initialises the position
    on it (:func:`kalman_reseed`, recorded as a prediction of kind 2 that the smoother does
    not cross), counted in ``gnss_state[GS_RESEEDS]``; ``out_reseed[k]`` gets the run's NIS
    sum, negated (NaN: no re-seed in step k).

    For the smoother (``rec_x`` with rows; none: no recording) every prediction is recorded
    as it starts: the filtered state and covariance before it, what it was (``rec_par``: 0 and
    β, drive for the GNSS error's move between fixes; 1 and dt, the extra acceleration
    variance for the motion) and the step it happened in; ``rec_n[0]`` counts them.

    ``s_path`` (K values, or none): the scale factor is not estimated but given, step by step
    — the Kalman filter an RBPF particle carries along its ancestral line (S known from
    each motion on, :mod:`pfnav.filters.rbpf`), which the RBPF's smoother re-runs.
    ``fix_take`` (a verdict per fix of the block, ``FIX_*`` of the model, or none: the filter
    judges itself): with it, the filter does what it is told, not what it would judge — a
    fix ``FIX_REJECTED`` moves the GNSS error to its time but updates nothing (the line's
    particle read it as an outlier, or the cloud as gross), one ``FIX_RELEASED`` re-seeds
    the filter on itself (:func:`kalman_reseed`), as the line's particle was."""
    c_track = track_share(theta)
    (dt, gamma, var_acc, use_acc, var_a_extra, fix_lo, fix_hi) = steps[:7]
    fix_t, fix_tau, fix_z, fix_var, fix_jump = steps[7:]
    record = rec_x.shape[0] > 0

    f = np.zeros((N_KF, N_KF))
    q = np.zeros((N_KF, N_KF))
    h = np.zeros(N_KF)
    gated = 0
    for k in range(dt.size):
        for j in range(fix_lo[k], fix_hi[k]):
            dt_fix = fix_t[j] - gnss_state[0] if np.isfinite(gnss_state[0]) else 0.0
            if np.isfinite(gnss_state[0]):
                be, qe = gnss_error_step(fix_t[j] - gnss_state[0], theta)
                if fix_jump[j] > 0.0:  # a gap's doubt (untouched elsewhere: bit for bit)
                    qe = math.sqrt(qe * qe + fix_jump[j])
                if record:
                    _record(x, p, 0.0, be, qe, k, rec_x, rec_p, rec_par, rec_step, rec_n)
                gnss_error_predict(x, p, be, qe)
            gnss_state[0] = fix_t[j]
            told = fix_take.size > 0
            if told and fix_take[j] == FIX_REJECTED:
                continue
            gnss_jacobian_row(fix_tau[j], h)
            h[E] = 1.0
            # the fix's σ as the fixes' scale says (given: the variance the caller used; with
            # the scale off exactly the declared one)
            lam = 1.0 if told else gnss_sigma_scale(gnss_state)
            nu = fix_z[j]
            s_nu = lam * fix_var[j]
            for a_ in range(N_KF):
                nu -= h[a_] * x[a_]
                for b_ in range(N_KF):
                    s_nu += h[a_] * p[a_, b_] * h[b_]
            s0 = s_nu - lam * fix_var[j]
            if fix_nis.size > 0:
                fix_nis[j] = nu * nu / s_nu
            if told:
                verdict = fix_take[j]
            else:
                verdict = judge_fix(gnss_state, fix_t[j], nu, s_nu, False, 1.0, gross_limit, 0)[0]
            if verdict == FIX_REJECTED:
                continue
            if verdict == FIX_RELEASED:
                if record:
                    _record(x, p, 2.0, 0.0, 0.0, k, rec_x, rec_p, rec_par, rec_step, rec_n)
                kalman_reseed(x, p, fix_tau[j], fix_z[j], fix_var[j], theta)
                if not told:
                    gnss_state[GS_RESEEDS] += 1.0
                    out_reseed[k] = -gnss_state[GS_RUN_SUMS + 5]
                gate_run[0] = 0
                continue
            if gate > 0.0 and nu * nu / s_nu > gate and gate_run[0] < gate_release:
                gated += 1
                gate_run[0] += 1
                continue
            gate_run[0] = 0
            r_used = fix_var[j]
            if not told:
                r_used = gnss_fix_variance(gnss_state, dt_fix, nu, s0, fix_var[j], theta)
            if fix_lam.size > 0:
                fix_lam[j] = r_used / fix_var[j]
            kf_scalar_update(x, p, h, r_used, nu)
        if use_acc[k]:
            given = s_path.size > 0
            if given:
                _pin_scale(x, p, s_path[k])
            if record:
                _record(x, p, 1.0, dt[k], var_a_extra[k], k, rec_x, rec_p, rec_par, rec_step, rec_n)
            kalman_transition(dt[k], theta, x[S], var_a_extra[k], f, q)
            f[E, E] = 1.0  # e moves only at fixes
            kf_predict(x, p, f, q)
            if given:
                _pin_scale(x, p, s_path[k])
            if unscented:
                ukf_acc_update(x, p, gamma[k], var_acc[k], flags)
            else:
                acc_jacobian_row(x, h)
                nu = gamma[k] - acc_mean(x[A], x[B], x[S])
                kf_scalar_update(x, p, h, var_acc[k], nu)
            # S lives in its prior's support: a linearised filter that reads road grade as a
            # scale factor would otherwise run it to −1, where the model has no meaning
            project_scale(x, p, theta[TH_S_MIN], theta[TH_S_MAX])
        for j in range(N_STATES):
            out_mean[k, j] = x[j]
            out_std[k, j] = math.sqrt(max(p[j, j], 0.0))
        if out_mean.shape[1] > N_STATES:
            zm, zv = track_moments(x[D], x[E], p[D, D], p[E, E], p[D, E], c_track)
            out_mean[k, N_STATES] = zm
            out_std[k, N_STATES] = math.sqrt(zv)
    return gated


def gross_reseeds(t: np.ndarray, reseed_nis: np.ndarray, reason: str) -> list[dict]:
    """The ``reseeds`` entries of a block: a step's time [s] where ``reseed_nis`` (the run's
    NIS sum, negated) is finite, with ``reason``."""
    return [
        {"t_s": float(t[i]), "reason": reason, "nis_sum": float(abs(reseed_nis[i]))}
        for i in np.flatnonzero(np.isfinite(reseed_nis))
    ]


class KalmanFilter(SequentialFilter):
    """EKF or UKF on the along-track model, online or in blocks.

    Parameters
    ----------
    model : AlongTrackModel
    kind : {"ekf", "ukf"}
    gate : float
        Reject GNSS fixes whose normalised innovation squared exceeds this (0: no gating).
    gate_release : int
        Take a fix whatever its innovation after this many rejections in a row.
    d0, v0 : float
        Prior means of position and velocity where the model's prior leaves them to the data.
    gross_limit : float, optional
        The NIS above which one fix is gross (:func:`gross_nis_limit`; default: that of the
        default divergence monitor, 35.9; ``inf``: none is).

    Attributes
    ----------
    reseeds : list of dict
        The re-seeds by runs of gross fixes so far: time (s), reason and the run's NIS sum
        (the particle filter's layout).
    """

    def __init__(
        self,
        model: AlongTrackModel,
        kind: str = "ekf",
        gate: float = 0.0,
        d0: float | None = None,
        v0: float | None = None,
        gate_release: int = 8,
        smooth: bool = False,
        gross_limit: float | None = None,
    ) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        super().__init__(model, d0, v0)
        self.kind = kind
        self.gate = float(gate)
        self.gate_release = int(gate_release)
        self._gate_run = np.zeros(1, dtype=np.int64)
        self.gross_limit = gross_nis_limit() if gross_limit is None else float(gross_limit)
        self.reseeds: list[dict] = []
        # per block: fix times, each fix's NIS and the variance scale it was used with
        self.fix_nis: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._flags = np.zeros(1, dtype=np.int64)  # the UKF's negative pivots
        mean, cov = model.prior_mean_cov(self.d_mean, self.v_mean)
        self.x = np.zeros(N_KF)
        self.x[:N_STATES] = mean
        self.p = np.zeros((N_KF, N_KF))
        self.p[:N_STATES, :N_STATES] = cov
        self.p[E, E] = model.gnss_gm_sigma_m**2
        self.gated = 0
        self.smooth = bool(smooth)
        self._records: list[tuple] = []  # per block: x⁺, P⁺, what, step (global)
        self._n_out = 0
        # the scale factor per IMU sample when it is given, not estimated, and which fixes
        # update the filter (None: all) — an RBPF line's filter (see kalman_steps)
        self.s_path: np.ndarray | None = None
        self.fix_take: np.ndarray | None = None
        self._n_fix = 0

    def _run(self, plan: StepPlan) -> FilterResult:
        k = plan.t.size
        mean = np.empty((k, N_OUT))
        std = np.empty((k, N_OUT))
        cap = (k + plan.fix_t.size) if self.smooth else 0
        rec = (
            np.empty((cap, N_KF)),
            np.empty((cap, N_KF, N_KF)),
            np.empty((cap, 3)),
            np.empty(cap, dtype=np.int64),
            np.zeros(1, dtype=np.int64),
        )
        reseed_nis = np.full(k, np.nan)
        nf = plan.fix_t.size
        fix_nis, fix_lam = np.full(nf, np.nan), np.full(nf, np.nan)
        gated = kalman_steps(
            self.x,
            self.p,
            plan.kernel_args(),
            self.gnss_state,
            self.theta,
            self.kind == "ukf",
            self.gate,
            self.gate_release,
            self._gate_run,
            self.gross_limit,
            mean,
            std,
            self._flags,
            *rec,
            np.empty(0)
            if self.s_path is None
            else np.ascontiguousarray(self.s_path[self._n_out : self._n_out + k]),
            np.empty(0, dtype=np.int8)
            if self.fix_take is None
            else np.ascontiguousarray(self.fix_take[self._n_fix : self._n_fix + plan.fix_t.size]),
            reseed_nis,
            fix_nis,
            fix_lam,
        )
        self.fix_nis.append((plan.fix_t.copy(), fix_nis, fix_lam))
        self.reseeds.extend(gross_reseeds(plan.t, reseed_nis, GROSS_REASON))
        self._n_fix += plan.fix_t.size
        if self.smooth:
            n = int(rec[4][0])
            self._records.append((rec[0][:n], rec[1][:n], rec[2][:n], rec[3][:n] + self._n_out))
        self._n_out += k
        self.gated += gated
        mix = {
            float(ts): (np.ones(1), mean[i : i + 1, 0].copy(), std[i : i + 1, 0].copy())
            for ts, i in zip(plan.snap_t, plan.snap_steps, strict=True)
        }
        return FilterResult.from_outputs(
            plan.t,
            mean,
            std,
            np.ones(k),  # one Gaussian: an effective sample size of one, never resampled
            np.zeros(k, dtype=bool),
            snapshot_mixtures=mix,
            gated=gated,
            negative_pivots=int(self._flags[0]),
        )

    def smoothed(self) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed means and standard deviations (K, 5) of the states
        (:meth:`smoothed_outputs` without the distance along the track)."""
        mean, std = self.smoothed_outputs()
        return mean[:, :N_STATES], std[:, :N_STATES]

    def smoothed_outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The Rauch–Tung–Striebel smoothed means and standard deviations (K, N_OUT: the states
        and the distance along the track) of every output so far, each given all the data
        (:func:`rts_backward` over the recorded predictions). Needs ``smooth=True``. Memory:
        one 6-vector and 6×6 matrix per IMU sample and fix, 330 B: an hour at 100 Hz is
        120 MB."""
        if not self.smooth:
            raise ValueError("the filter was not built with smooth=True")
        if self._records:
            rx, rp, rpar, rstep = (np.concatenate(c) for c in zip(*self._records, strict=True))
        else:
            rx, rp, rpar = np.empty((0, N_KF)), np.empty((0, N_KF, N_KF)), np.empty((0, 3))
            rstep = np.empty(0, dtype=np.int64)
        sm_x = np.empty_like(rx)
        sm_var = np.empty_like(rx)
        sm_cde = np.empty(rx.shape[0])
        rts_backward(rx, rp, rpar, self.theta, self.x, self.p, sm_x, sm_var, sm_cde)
        # output j is the state before the first motion after it (the fixes between take
        # the state at its time); after the last motion, the final filtered state
        motion = np.nonzero(rpar[:, 0] == 1.0)[0]
        pos = np.searchsorted(rstep[motion], np.arange(self._n_out), side="right")
        mean = np.empty((self._n_out, N_OUT))
        var = np.empty((self._n_out, N_OUT))
        has = pos < motion.size
        node = motion[np.minimum(pos, max(motion.size - 1, 0))]
        c = track_share(self.theta)
        if has.any():
            nd = node[has]
            mean[has, :N_STATES] = sm_x[nd, :N_STATES]
            var[has, :N_STATES] = sm_var[nd, :N_STATES]
            mean[has, N_STATES] = sm_x[nd, D] + c * sm_x[nd, E]
            var[has, N_STATES] = sm_var[nd, D] + c * c * sm_var[nd, E] + 2.0 * c * sm_cde[nd]
        mean[~has, :N_STATES] = self.x[:N_STATES]
        var[~has, :N_STATES] = np.maximum(np.diag(self.p)[:N_STATES], 0.0)
        mean[~has, N_STATES] = self.x[D] + c * self.x[E]
        var[~has, N_STATES] = self.p[D, D] + c * c * self.p[E, E] + 2.0 * c * self.p[D, E]
        return mean, np.sqrt(np.maximum(var, 0.0))
