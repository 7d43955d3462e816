"""What every along-track filter shares: turning samples and fixes into prepared steps, and the
online (one sample at a time) and block interfaces around a compiled kernel.

A filter subclasses :class:`SequentialFilter` and implements :meth:`SequentialFilter._run`,
which runs its kernel over a :class:`StepPlan`. The plan fixes the model's time conventions
once for all filters: the first IMU sample starts the clock (its accelerometer value carries no
weight; the prior's spread of ``a`` enters the next step), a GNSS fix belongs to the first IMU
sample at or after it, and the accelerometer's variance per sample is n_a²/dt.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from pfnav.models.along_track import N_GNSS_STATE, N_STATES, AlongTrackModel


@dataclass
class FilterResult:
    """Per-sample estimates of a filter run.

    Attributes
    ----------
    t : ndarray (K,)
        IMU sample times, s.
    mean, std : ndarray (K, 5)
        Posterior mean and standard deviation of [d, v, a, b, S] after each sample.
    ess : ndarray (K,)
        Effective sample size after the sample's update (1 for Kalman filters: one Gaussian).
    resampled : ndarray (K,) of bool
    snapshots : dict[float, tuple[ndarray, ndarray]]
        Particle filters: requested time → (particles (N, 5), normalised weights (N,)).
    snapshot_mixtures : dict[float, tuple[ndarray, ndarray, ndarray]]
        Gaussian filters: requested time → (weights, position means m, position σ m) of the
        Gaussian mixture (one component for a Kalman filter) that is the position posterior.
    gated : int
        GNSS fixes rejected by innovation gating.
    negative_pivots : int
        UKF: factorisations of P that met a negative pivot so far (P not positive
        semi-definite; the direction was dropped from the sigma points). Should stay 0.
    track_mean, track_std : ndarray (K,)
        Mean and σ [m] of the distance along the fixes' track, d + c·e
        (:func:`pfnav.models.along_track.track_share`): what a sensor log's solution puts on
        the map and is scored by. Empty when a filter does not give it.
    """

    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    ess: np.ndarray
    resampled: np.ndarray
    snapshots: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    snapshot_mixtures: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=dict
    )
    runtime_s: float = 0.0
    gated: int = 0
    negative_pivots: int = 0
    track_mean: np.ndarray = field(default_factory=lambda: np.empty(0))
    track_std: np.ndarray = field(default_factory=lambda: np.empty(0))

    PER_SAMPLE = ("t", "mean", "std", "ess", "resampled", "track_mean", "track_std")

    @classmethod
    def from_outputs(cls, t: np.ndarray, mean: np.ndarray, std: np.ndarray, *args, **kw):
        """A result from a kernel's output rows (K, N_OUT): the states, then the distance
        along the fixes' track (column ``Z_TRACK``)."""
        from pfnav.models.along_track import Z_TRACK

        return cls(
            t, mean[:, :N_STATES], std[:, :N_STATES], *args, **kw,
            track_mean=mean[:, Z_TRACK].copy(), track_std=std[:, Z_TRACK].copy(),
        )  # fmt: skip  # the fields with a row per sample


@dataclass
class StepPlan:
    """A block of IMU samples and the fixes inside it, laid out for a compiled kernel."""

    t: np.ndarray
    dt: np.ndarray
    gamma: np.ndarray
    var_acc: np.ndarray
    use_acc: np.ndarray
    var_a_extra: np.ndarray
    fix_lo: np.ndarray
    fix_hi: np.ndarray
    fix_t: np.ndarray
    fix_tau: np.ndarray
    fix_z: np.ndarray
    fix_var: np.ndarray
    snap_t: np.ndarray
    snap_steps: np.ndarray
    # per fix: variance [m²] added to the GNSS-error state's step before it (a gap's doubt)
    fix_jump: np.ndarray

    def kernel_args(self) -> tuple:
        """The step arrays as the compiled kernels take them, one tuple in this order:
        (dt, gamma, var_acc, use_acc, var_a_extra, fix_lo, fix_hi, fix_t, fix_tau, fix_z,
        fix_var, fix_jump). Each writable and C-contiguous: a read-only one (a view of a
        file's buffer) would be a second signature, compiled again (12 s for the PF's)."""
        arrays = (
            self.dt,
            self.gamma,
            self.var_acc,
            self.use_acc,
            self.var_a_extra,
            self.fix_lo,
            self.fix_hi,
            self.fix_t,
            self.fix_tau,
            self.fix_z,
            self.fix_var,
            self.fix_jump,
        )
        return tuple(np.require(a, requirements=("C", "W")) for a in arrays)


def initial_guess(gnss_t: np.ndarray, gnss_d: np.ndarray, window_s: float = 3.0) -> tuple:
    """Prior means of (d, v) from the data: a robust (Theil–Sen) line through the fixes of the
    first ``window_s`` seconds, its value at the first fix and its slope (0 with fewer than
    two fixes). Robust because one outlier among the first fixes would otherwise set the
    prior tens of metres and several m/s off, and an EKF that gates innovations would then
    reject every good fix after it."""
    if gnss_t.size == 0:
        return 0.0, 0.0
    sel = gnss_t <= gnss_t[0] + window_s
    if sel.sum() < 2:
        return float(gnss_d[0]), 0.0
    return theil_sen(gnss_t[sel] - gnss_t[0], gnss_d[sel])


def theil_sen(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """The Theil–Sen line through (x, y): the median of the slopes between every pair of
    points with distinct x, and the intercept median(y) − slope·median(x) — what
    ``scipy.stats.theilslopes`` returns (``tests/test_filter_runs.py`` holds them equal), in
    numpy: the few fixes of a start do not need scipy.stats, whose import takes 0.6 s of
    every along-track run. Returns (intercept, slope)."""
    i, j = np.triu_indices(x.size, 1)
    dx = x[j] - x[i]
    ok = dx != 0.0
    slope = float(np.median((y[j] - y[i])[ok] / dx[ok])) if ok.any() else 0.0
    return float(np.median(y) - slope * np.median(x)), slope


class SequentialFilter:
    """Online and block interface shared by the along-track filters.

    Parameters
    ----------
    model : AlongTrackModel
    d0, v0 : float
        Prior means of position (m) and velocity (m/s) where the model's prior leaves them to
        the data (see :func:`initial_guess`).
    """

    def __init__(
        self, model: AlongTrackModel, d0: float | None = None, v0: float | None = None
    ) -> None:
        self.model = model
        self.theta = model.theta
        prior = model.prior
        self.d_mean = prior.d_mean if prior.d_mean is not None else (d0 or 0.0)
        self.v_mean = prior.v_mean if prior.v_mean is not None else (v0 or 0.0)
        self.t_prev = math.nan
        self.n_steps = 0
        # fixes after the last sample: (t, d, white variance, the jump variance before it)
        self._pending: list[tuple[float, float, float, float]] = []
        self._snap_pending: set[float] = set()  # snapshot times after the last sample
        self.skipped_gnss_before_start = 0
        # between fixes: the time of the last fix used, the monitor's and the outlier
        # mixture's runs, releases and re-seeds (layout ``GS_*`` of the model)
        self.gnss_state = np.zeros(N_GNSS_STATE)
        self.gnss_state[0] = math.nan

    # online interface -------------------------------------------------------------------
    def add_gnss(self, t: float, d: float, var: float | None = None) -> None:
        """Queue a GNSS fix (time s, along-track position m, white-noise variance m²); it is
        used by the first IMU sample at or after ``t``."""
        if var is None:
            var = self.model.gnss_sigma_m**2
        self._pending.append((float(t), float(d), float(var), 0.0))

    def step(self, t: float, gamma: float) -> tuple[np.ndarray, np.ndarray, float]:
        """Process one accelerometer sample; returns (mean (5,), std (5,), ess)."""
        none = np.empty(0)  # the fixes queued by add_gnss are the process's own
        res = self.process(
            np.array([t], dtype=float), np.array([gamma], dtype=float), none, none, none
        )
        return res.mean[0], res.std[0], float(res.ess[0])

    # block interface ---------------------------------------------------------------------
    def process(
        self,
        t: np.ndarray,
        gamma: np.ndarray,
        gnss_t: np.ndarray,
        gnss_d: np.ndarray,
        gnss_var: np.ndarray,
        snapshot_times: tuple[float, ...] = (),
        gnss_jump: np.ndarray | None = None,
    ) -> FilterResult:
        """Process a block of IMU samples (times s, forward specific force m/s²) and GNSS
        fixes (times s, along-track positions m, white variances m², and optionally
        ``gnss_jump``: per fix the variance m² the GNSS-error state gains before it, the doubt
        a gap leaves in the distance the fixes are counted in).

        ``t`` must be strictly increasing and later than every sample already processed; it
        may be empty (the block's fixes then only wait). A fix is used at the first IMU
        sample at or after it, whichever block that sample comes in: fixes after the block's
        last sample wait for the next block (with those :meth:`add_gnss` queued), so a log
        fed in blocks split anywhere — fixes with the block of their time or any earlier
        one — gives the whole run's estimates. Fixes before the run's first sample, or given
        after the sample they belong to was processed, cannot be used and are counted in
        ``skipped_gnss_before_start``.
        """
        t = np.asarray(t, dtype=float)
        gamma = np.asarray(gamma, dtype=float)
        gnss_t, gnss_d, gnss_var = (np.asarray(c, dtype=float) for c in (gnss_t, gnss_d, gnss_var))
        jump = np.zeros(gnss_t.size) if gnss_jump is None else np.asarray(gnss_jump, float)
        if jump.shape != gnss_t.shape:
            raise ValueError(f"gnss_jump has {jump.size} entries for {gnss_t.size} fixes")
        if self._pending:
            # the fixes an earlier block (or add_gnss) left waiting come first: a stable sort
            # then keeps fixes of one time in the order they were given
            pt, pd, pv, pj = (np.array(c, dtype=float) for c in zip(*self._pending, strict=True))
            self._pending = []
            gnss_t, gnss_d, gnss_var = np.r_[pt, gnss_t], np.r_[pd, gnss_d], np.r_[pv, gnss_var]
            jump = np.r_[pj, jump]
        if t.size == 0:
            self._snap_pending |= {float(v) for v in snapshot_times}
            self._pending.extend(
                (float(a), float(b), float(c), float(e))
                for a, b, c, e in zip(gnss_t, gnss_d, gnss_var, jump, strict=True)
            )
            empty = np.empty((0, N_STATES))
            return FilterResult(t, empty, empty.copy(), np.empty(0), np.zeros(0, dtype=bool))
        plan = self._plan(t, gamma, gnss_t, gnss_d, gnss_var, jump, snapshot_times)
        t0 = time.perf_counter()
        res = self._run(plan)
        res.runtime_s = time.perf_counter() - t0
        self.n_steps += t.size
        self.t_prev = float(t[-1])
        return res

    def _run(self, plan: StepPlan) -> FilterResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def _plan(self, t, gamma, gnss_t, gnss_d, gnss_var, jump, snapshot_times) -> StepPlan:
        k = t.size
        first = self.n_steps == 0
        t_prev = np.empty(k)
        t_prev[0] = t[0] if first else self.t_prev
        t_prev[1:] = t[:-1]
        dt = t - t_prev
        safe_dt = np.where(dt > 0, dt, 1.0)
        var_acc = np.where(dt > 0, self.model.acc_noise_density**2 / safe_dt, 1.0)
        var_a_extra = np.where(self.n_steps + np.arange(k) == 1, self.model.prior.a_sigma**2, 0.0)

        order = np.argsort(gnss_t, kind="stable")
        gnss_t, gnss_d, gnss_var, jump = gnss_t[order], gnss_d[order], gnss_var[order], jump[order]
        start_t = t[0] if first else self.t_prev
        early = gnss_t < start_t if first else gnss_t <= start_t
        self.skipped_gnss_before_start += int(early.sum())
        gnss_t, gnss_d, gnss_var, jump = (c[~early] for c in (gnss_t, gnss_d, gnss_var, jump))
        step_of_fix = np.searchsorted(t, gnss_t, side="left")
        inside = step_of_fix < k
        for tt, dd, vv, jj in zip(
            gnss_t[~inside], gnss_d[~inside], gnss_var[~inside], jump[~inside], strict=True
        ):
            self._pending.append((float(tt), float(dd), float(vv), float(jj)))
        gnss_t, gnss_d, gnss_var, jump = (c[inside] for c in (gnss_t, gnss_d, gnss_var, jump))
        step_of_fix = step_of_fix[inside]
        steps = np.arange(k)
        # a snapshot too is taken at the first sample at or after its time: one after this
        # block waits for the next, one at or before the last block's end was taken (or is
        # too late to take)
        snap_t = np.asarray(sorted(set(snapshot_times) | self._snap_pending), dtype=float)
        if not first:
            snap_t = snap_t[snap_t > self.t_prev]
        snap_steps = np.searchsorted(t, snap_t, side="left")
        keep = snap_steps < k
        self._snap_pending = {float(v) for v in snap_t[~keep]}
        return StepPlan(
            t=t,
            dt=dt,
            gamma=np.ascontiguousarray(gamma, dtype=float),
            var_acc=var_acc,
            use_acc=dt > 0,
            var_a_extra=var_a_extra,
            fix_lo=np.searchsorted(step_of_fix, steps, side="left").astype(np.int64),
            fix_hi=np.searchsorted(step_of_fix, steps, side="right").astype(np.int64),
            fix_t=np.ascontiguousarray(gnss_t),
            fix_tau=gnss_t - t_prev[step_of_fix],
            fix_z=np.ascontiguousarray(gnss_d),
            fix_var=np.ascontiguousarray(gnss_var),
            fix_jump=np.ascontiguousarray(jump),
            snap_t=snap_t[keep],
            snap_steps=snap_steps[keep].astype(np.int64),
        )
