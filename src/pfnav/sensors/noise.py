"""The white noise an inertial sensor shows in its own log, for the filter to assume.

A filter's accelerometer and gyro noise densities must cover what the sensor really delivers
on the platform: its own white noise plus the vibration of the engine, the road or the steps,
which on a running car is ten times a datasheet's figure. Both are in the log. Over a tenth
of a second the motion itself barely changes, so a sample's departure from the mean of the
0.1 s around it is noise; its robust spread (1.4826 × the median absolute deviation: the
occasional pothole or footfall does not set it) over the whole log, corrected for the part the
local mean removes, is the per-sample sigma σ, and the density is σ/√f_s. The axes' median
gives the one figure the models take (they assume one density for the three axes).
Motion that changes much within the window (several m/s² at 2 Hz and more) would read as
noise: the estimate errs on the side of a filter that trusts its sensor less.

On a simulated IMU with white noise of known density this recovers it within a few per cent
(``tests/test_noise.py``); on drive0708 it finds about 0.024 m/s²/√Hz and 0.095 °/s/√Hz,
where the hand-tuned example config had held 0.02 and 0.1.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import uniform_filter1d

WINDOW_S = 0.1  # the motion's own change over it is far below the vibration's
BATCHES = 16  # batch means for the white GNSS figure's standard error


def white_noise_density(t: np.ndarray, x: np.ndarray, window_s: float = WINDOW_S) -> float:
    """The white-noise density of samples ``x`` (K, n_axes) at times ``t`` [s], in x's units
    per √Hz: the median over axes of the robust spread about the local ``window_s`` mean,
    divided by √(sample rate). NaN when the log is shorter than a few windows."""
    x = np.asarray(x, float).reshape(len(t), -1)
    rate = 1.0 / float(np.median(np.diff(t)))
    k = max(3, int(round(window_s * rate)))
    if x.shape[0] < 10 * k:
        return math.nan
    resid = x - uniform_filter1d(x, k, axis=0, mode="nearest")
    mad = np.median(np.abs(resid - np.median(resid, axis=0)), axis=0)
    # a white sample minus the mean of k samples around it (itself among them) has
    # variance σ²(1 − 1/k)
    sigma = 1.4826 * mad / math.sqrt(1.0 - 1.0 / k)
    return float(np.median(sigma) / math.sqrt(rate))


def fix_white_sigma(
    t: np.ndarray, pos_ne_m: np.ndarray, vel_ne_mps: np.ndarray | None = None
) -> tuple[float, dict]:
    """The white (fix-to-fix independent) part of GNSS positions' error, per horizontal axis
    [m], read from the fixes alone; NaN when fewer than 20 evenly spaced fixes give it.

    A receiver's error is a slow wander (multipath, atmosphere, its own smoothing) plus a
    white jitter; only the white part averages away in a filter, so the split decides how
    far the filter may trust many fixes over one. Between two fixes ``dt`` apart (at the
    median spacing; a gap breaks the chain) the displacement less what the velocities say,
    ``r_k = p_{k+1} − p_k − (v_k + v_{k+1}) dt / 2``, holds the white error's difference
    ``w_{k+1} − w_k``, the slow error's increment and the velocity noise. Of these only the
    white difference makes neighbouring ``r`` anti-correlated: its lag-1 autocovariance is
    −σ_w² (the slow error's increments are independent, the velocity noise adds
    +(σ_v dt)²/4, the trapezoid's error of a changing acceleration is positive), so
    σ_w² = −γ₁. Without velocities the second differences ``p_{k+1} − 2p_k + p_{k−1}`` hold
    the acceleration (smooth), the slow error's increments' difference (q) and the white
    error's second difference: γ₀ = 6σ_w² + 2q, γ₁ = −4σ_w² − q, so σ_w² = −(γ₀ + 2γ₁)/2
    (used too where too few neighbouring rows carry velocities). Anything smooth left in the
    differences pulls the figure down, towards a slow error the filter does not average away.
    Two things push it up: the fixes' time-tag jitter (white too: 3 ms at 11 m/s reads as
    2.5 cm) and a slow error whose correlation time is only a few fix intervals (its
    increments' lag-1 covariance is −σ²(1 − e^(−Δt/τ))²: nil at τ = 30 s and 10 Hz). Samples
    beyond 5 robust σ (an outlier, a jump) are left out of the moments.

    Parameters
    ----------
    t : (K,) fix times [s]
    pos_ne_m : (K, 2) north/east positions [m] in any local frame
    vel_ne_mps : (K, 2) north/east velocities [m/s], NaN where none; None: none at all

    Returns
    -------
    sigma_m : the white sigma per horizontal axis [m] (the axes' variances averaged)
    info : how it was read (``method``, ``pairs``) and ``sigma_low_m``, the figure less two
        standard errors (from batch means; 0 when the spread reaches it)
    """
    t = np.asarray(t, float)
    p = np.asarray(pos_ne_m, float)
    if t.size < 22:
        return math.nan, {"method": "too few fixes", "pairs": 0}
    dt = np.diff(t)
    step = float(np.median(dt))
    even = np.abs(dt - step) <= 0.25 * step
    got = None
    if vel_ne_mps is not None:
        v = np.asarray(vel_ne_mps, float)
        r = np.diff(p, axis=0) - 0.5 * (v[1:] + v[:-1]) * dt[:, None]
        got = _lag1_white(r, even & np.isfinite(r).all(axis=1), "velocity-corrected differences")
    if got is None or got[1]["pairs"] < MIN_PAIRS:
        # no velocities, or too few neighbouring rows with them (NaN scattered among them)
        r = p[2:] - 2.0 * p[1:-1] + p[:-2]
        ok = even[1:] & even[:-1] & np.isfinite(r).all(axis=1)
        got = _lag1_white(r, ok, "second differences")
    return got


MIN_PAIRS = 20  # neighbouring differences the white GNSS figure needs
PAIRS_PER_BATCH = 8  # a batch mean over fewer misses the neighbours' correlation


def _lag1_white(r: np.ndarray, ok: np.ndarray, method: str) -> tuple[float, dict]:
    """The white variance's estimate from the differences ``r`` (M, 2) [m] valid at ``ok``
    (see :func:`fix_white_sigma`), its figure less two standard errors, and the pairs used."""
    if not ok.any():
        return math.nan, {"method": method, "pairs": 0}
    r = r - np.median(r[ok], axis=0)
    spread = 1.4826 * np.median(np.abs(r[ok]), axis=0)
    ok = ok & (np.abs(r) <= 5.0 * np.maximum(spread, 1e-9)).all(axis=1)
    both = ok[1:] & ok[:-1]  # neighbours both valid
    n = int(both.sum())
    if n < MIN_PAIRS:
        return math.nan, {"method": method, "pairs": n}
    x0, x1 = r[:-1][both], r[1:][both]
    g1 = np.sum(x0 * x1, axis=1) / 2.0  # per axis, per pair
    if method == "second differences":
        var_k = -(np.sum(x0 * x0, axis=1) / 2.0 + 2.0 * g1) / 2.0
    else:
        var_k = -g1
    var = float(np.mean(var_k))
    # its standard error from batch means (neighbouring products are correlated): the
    # caller subtracts the white share it can vouch for, var − 2 se, since the slow rest is
    # what the filter cannot average away (the difference of two near-equal variances is
    # ill-conditioned: 0.42 read against a reported 0.427 leaves 0.06 of slow error where
    # the truth had 0.15)
    n_b = max(2, min(BATCHES, n // PAIRS_PER_BATCH))
    batches = np.array_split(var_k, n_b)
    se = float(np.std([b.mean() for b in batches], ddof=1) / math.sqrt(n_b))
    info = {
        "method": method,
        "pairs": n,
        "sigma_low_m": math.sqrt(max(var - 2.0 * se, 0.0)),
    }
    return math.sqrt(max(var, 0.0)), info


# the white-dominated differences of positions against independent velocities have a
# variance at least twice their lag-1 anticovariance (2σ_w² + (σ_v dt)²/2 against σ_w² −
# (σ_v dt)²/4); velocities taken from the positions themselves give 1.33 (central
# differences) or 1.5 (backward ones): below this the velocities cannot vouch for the wander
INDEPENDENT_VELOCITY_RATIO = 1.8
SLOW_BATCHES = 8  # batch means for the slow figure's standard error


def fix_slow_sigma(
    t: np.ndarray,
    pos_ne_m: np.ndarray,
    vel_ne_mps: np.ndarray,
    tau_s: float,
    white_m: float,
    velocity_lag_s: float = 0.0,
) -> tuple[float, dict]:
    """An upper bound [m] on the slow (Gauss–Markov, correlation time ``tau_s`` [s]) part of
    GNSS positions' error per horizontal axis, read from the positions against the
    receiver's own velocities; NaN where the fixes cannot give it.

    A receiver's velocity comes from the Doppler shift, not from its positions, so the
    positions less the velocities' integral, ``c_k = p_k − ∫v``, hold the position error
    (white ``w`` and slow ``s``) and the velocity noise's random walk, not the motion. Over a
    lag L: ``E (c_{k+L} − c_k)² = 2σ_s²(1 − e^(−L/τ)) + 2σ_w² + q_v²·L`` per axis, so
    ``σ_s² ≤ (D(L) − 2σ_w²) / (2(1 − e^(−L/τ)))`` — an upper bound, the velocities' walk left
    in (a receiver that over-declares its position σ over-declares its velocity σ too: the
    walk is not subtracted on its word). The bound takes D's batch-means standard error
    twice above (never below what T/L nearly independent increments leave, over the T of
    unbroken track) and the white figure's low value (``white_m``, the caller's), at L = τ,
    2τ, 4τ … while two lags' worth of track is unbroken, the largest (a wander slower than
    τ shows at the longer lags): 1-2 % of 180 s tracks and none of 600 s ones read a bound
    below the true wander in ``tests/test_noise.py``'s Monte Carlo; a wander far slower
    than τ on a log only a few of its times long reads low (τ 300 s over 600 s: a median
    of 0.93 for 1 m, below it on 64 % of seeds: a finite log's variance). A gap breaks the
    chain; the velocities describe ``t − velocity_lag_s`` and are read at ``t`` for it.

    What it cannot see: an error the Doppler shares with the code — the troposphere's,
    the orbit's and clock's, whose rate the velocity carries, so that ∫v follows them (the
    caller keeps a share of the reported σ for them). And velocities made from the
    positions vouch for no wander at all: where the variance of the differences is below
    :data:`INDEPENDENT_VELOCITY_RATIO` times their lag-1 anticovariance (4/3 for central
    differences of white positions, 3/2 for backward ones; at least 2 for independent
    velocities), or where that anticovariance is nil, NaN is returned, with why in
    ``info["method"]``. The ratio rules out velocities made from the positions; it does not
    show that the jitter dominates (RTK fixes pass it on their velocities' noise alone).

    Parameters
    ----------
    t : (K,) fix times [s]
    pos_ne_m : (K, 2) north/east positions [m] in any local frame
    vel_ne_mps : (K, 2) north/east velocities [m/s], NaN where none
    tau_s : the slow error's correlation time [s]
    white_m : the white sigma per axis [m] the fixes vouch for (its low figure)
    velocity_lag_s : how late the velocities are [s]

    Returns
    -------
    sigma_high_m : the bound per axis [m] (NaN: not read)
    info : ``method``, ``lag_s``, ``pairs``, ``sigma_m`` (the point figure), ``ratio``
    """
    t = np.asarray(t, float)
    p = np.asarray(pos_ne_m, float)
    v = np.asarray(vel_ne_mps, float)
    out = {"method": "", "lag_s": float(tau_s), "pairs": 0}
    have = np.isfinite(v).all(axis=1) if v.ndim == 2 else np.zeros(t.size, bool)
    if t.size < 22 or not tau_s > 0.0 or have.sum() < 22:
        out["method"] = "too few fixes with velocities"
        return math.nan, out
    dt = np.diff(t)
    step = float(np.median(dt))
    m = int(round(tau_s / step))
    vi = np.column_stack([np.interp(t + velocity_lag_s, t[have], v[have, j]) for j in range(2)])
    vi[~have] = np.nan
    even = np.abs(dt - step) <= 0.25 * step
    r = np.diff(p, axis=0) - 0.5 * (vi[1:] + vi[:-1]) * dt[:, None]
    ok = even & np.isfinite(r).all(axis=1)
    both = ok[1:] & ok[:-1]
    if both.sum() < MIN_PAIRS or m < 1 or t.size <= 2 * m:
        out["method"] = "too few evenly spaced fixes with velocities"
        return math.nan, out
    rc = r - np.median(r[ok], axis=0)
    g0 = float(np.mean(np.sum(rc[ok] ** 2, axis=1)) / 2.0)
    g1 = float(np.mean(np.sum(rc[:-1][both] * rc[1:][both], axis=1)) / 2.0)
    ratio = g0 / -g1 if g1 < 0.0 else math.inf
    out["ratio"] = ratio
    if not (ratio >= INDEPENDENT_VELOCITY_RATIO and math.isfinite(ratio)):
        out["method"] = (
            "velocities that follow the positions"
            if ratio < INDEPENDENT_VELOCITY_RATIO
            else "no anticovariance in the differences: the velocities cannot be checked"
        )
        return math.nan, out
    # c over chains of even steps with velocities (a break starts a new chain); the chain
    # index counts the breaks before each fix: equal at both ends of a pair, none between
    chain = np.concatenate([[0], np.cumsum(~ok)])
    inc = np.where(ok[:, None], 0.5 * (vi[1:] + vi[:-1]) * dt[:, None], 0.0)
    c = p - np.concatenate([np.zeros((1, 2)), np.cumsum(inc, axis=0)])
    best = None
    lag = m
    while t.size > 2 * lag:
        got = _slow_at_lag(c, chain, lag, step, tau_s, white_m)
        if got is None:
            break
        if best is None or got[0] > best[0]:
            best = got
        lag *= 2  # a wander slower than τ shows at longer lags
    if best is None:
        out["method"] = "too little unbroken track over the slow error's correlation time"
        return math.nan, out
    high, point, pairs, lag_s = best
    out.update(
        method="positions against the integrated velocities",
        lag_s=lag_s,
        pairs=pairs,
        sigma_m=point,
    )
    return high, out


def _slow_at_lag(
    c: np.ndarray, chain: np.ndarray, m: int, step: float, tau_s: float, white_m: float
) -> tuple[float, float, int, float] | None:
    """The slow wander's bound and point figure [m] from the increments of ``c`` (positions
    less the integrated velocities, (K, 2) [m]) over ``m`` fixes within one chain, their
    count and the lag [s]; None where fewer than two lags' worth of pairs are unbroken."""
    d = c[m:] - c[:-m]
    same = (chain[m:] == chain[:-m]) & np.isfinite(d).all(axis=1)
    if same.sum() < 2 * m:
        return None
    d = d[same] - np.median(d[same], axis=0)  # a constant velocity bias is not a wander
    q = np.mean(d**2, axis=1)  # per axis
    n_b = max(2, min(SLOW_BATCHES, q.size // m))
    means = [b.mean() for b in np.array_split(q, n_b)]
    big_d, se = float(np.mean(q)), float(np.std(means, ddof=1) / math.sqrt(n_b))
    lag_s = m * step
    # a wander's squared increments over L are correlated over L: few batches of a short
    # track understate their spread (an honest 2 m wander read below 2 m on 38 % of 180 s
    # tracks); the mean of T/L nearly independent ones has a relative error near √(2L/T),
    # taken twice over for a bound that errs high
    slow_part = max(big_d - 2.0 * white_m**2, 0.0)
    se = max(se, slow_part * math.sqrt(4.0 * lag_s / (q.size * step)))
    k = 2.0 * (1.0 - math.exp(-lag_s / tau_s))
    high = math.sqrt(max(big_d + 2.0 * se - 2.0 * white_m**2, 0.0) / k)
    return high, math.sqrt(slow_part / k), int(same.sum()), lag_s


SWAY_RUN_S = 10.0  # an unbroken moving run this long at least is read
SWAY_MIN_S = 30.0  # of unbroken moving track, for a correlation time of about a second


def sway_sigma(
    t_imu: np.ndarray,
    yaw_rate_rps: np.ndarray,
    t_fix: np.ndarray,
    vel_ne_mps: np.ndarray,
    moving: np.ndarray,
    update_dt_s: float,
) -> tuple[float, float, dict]:
    """A carried sensor's sideways velocity, read from the log: the point behind it that
    follows the path (its forward lever [m], FRD x) and the white-noise sigma [m/s] that a
    sideways-velocity pseudo-measurement taken every ``update_dt_s`` [s] at that point must
    have to carry no more information than the rest of the sway gives; NaN where the log
    cannot tell.

    A hand does not hold a sensor on the walking direction. In a turn the path and the
    hand's heading part for a moment: the sensor's sideways velocity follows
    ``L·speed·ω_z`` (walk0827: L = 0.50 s), as a car's IMU ahead of its rear axle by d sees
    ``d·ω_z``, so the constraint holds at ``l_x = −L·speed``, behind the hand for L > 0
    (the velocity turning before the sensor does). What is left sways over a second or two: a
    correlated process, not white noise at the update rate. Taken as white at 10 Hz, a
    constraint of σ = 0.5 m/s at the sensor claimed the sideways velocity known far better
    than that (walk0827's 3-D runs covered 0.54-0.78 inside their outage windows). What
    matters for the drift is the sway's low-frequency density ``S = 2σ_s²τ`` (σ_s its spread,
    τ the integral of its autocorrelation up to the first zero, which leaves out a swing
    back's negative lobe, so S errs high): white rows every Δt carry the same when
    ``σ² = S / Δt``.

    The sway is read before the filter, from the sensor's heading rate against the fixes'
    course: ``δ = course − ∫ω_z dt`` holds the mount's residual yaw (a constant, the mount
    estimate's to answer for), the gyro bias's ramp (the filter's bias state follows it) —
    a line fitted over each unbroken run of at least :data:`SWAY_RUN_S` takes both out —
    and the hand's yaw to the path (a rest that does not decorrelate within a run keeps the
    integral so far, ``decorrelated`` false); the sideways velocity is
    ``speed · sin δ``, and ``L`` its least-squares slope on ``speed·ω_z`` (the same line
    taken out; ω_z the sample's, as the constraint takes it). The
    approximation: ``ω_z`` (the vehicle frame's, FRD) is taken as the heading rate, which
    holds for a frame within a few degrees of level (the mount makes it so on average); the
    course's own noise (σ_v / speed) enters as white and adds its σ_v.

    Parameters
    ----------
    t_imu : (N,) IMU times [s]
    yaw_rate_rps : (N,) the vehicle frame's z rate (FRD) [rad/s]
    t_fix : (K,) fix times [s], same clock
    vel_ne_mps : (K, 2) the fixes' north/east velocities [m/s], NaN where none
    moving : (K,) the fixes to read (moving, not in an outage window)
    update_dt_s : the pseudo-measurement's update interval [s]

    Returns
    -------
    sigma_mps : the white sigma at ``update_dt_s`` (NaN: not read)
    lever_x_m : the constraint point's forward lever from the sensor [m] (NaN: not read)
    info : ``method``, ``seconds`` of moving track read, ``turn_slope_s`` (L), ``sideways_mps``
        (the sideways velocity's spread), ``sway_mps`` (σ_s, the rest), ``tau_s``
    """
    t_fix = np.asarray(t_fix, float)
    t_imu = np.asarray(t_imu, float)
    w = np.asarray(yaw_rate_rps, float)
    v = np.asarray(vel_ne_mps, float)
    # a fix outside the IMU's span has no heading to compare with
    inside = (t_fix >= t_imu[0]) & (t_fix <= t_imu[-1]) if t_imu.size else np.zeros(0, bool)
    ok = np.asarray(moving, bool) & np.isfinite(v).all(axis=1) & inside
    out: dict = {"method": "", "seconds": 0.0}
    if ok.sum() < 10 or t_imu.size < 10:
        out["method"] = "too few moving fixes with velocities"
        return math.nan, math.nan, out
    step = float(np.median(np.diff(t_fix[ok])))
    if not step > 0.0:
        out["method"] = "the fixes' times do not advance"
        return math.nan, math.nan, out
    # the heading from the gyro (trapezoid integral)
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t_imu))])
    # a uniform grid of the fixes' spacing; a point is read where a moving fix lies within
    # half a step of it
    grid = np.arange(t_fix[ok][0], t_fix[ok][-1] + 0.5 * step, step)
    idx = np.clip(np.searchsorted(t_fix, grid), 1, t_fix.size - 1)
    nearest = np.where(np.abs(t_fix[idx - 1] - grid) < np.abs(t_fix[idx] - grid), idx - 1, idx)
    near = ok[nearest] & (np.abs(t_fix[nearest] - grid) <= 0.5 * step)
    vn, ve = v[nearest, 0], v[nearest, 1]
    tn = t_fix[nearest]
    delta = np.arctan2(ve, vn) - np.interp(tn, t_imu, psi)
    # the rate as the constraint will see it: the sample's, a step's wobble and all (its
    # share the slope does not explain stays in the sway)
    turn = np.hypot(vn, ve) * np.interp(tn, t_imu, w)
    # unwrap within each unbroken run of read points and take out the mount's yaw and the
    # gyro bias's ramp (a line in time: the filter estimates both as states)
    run = np.concatenate([[0], np.cumsum(~near[1:] | ~near[:-1])])
    lat = np.full(grid.size, np.nan)
    for r in np.unique(run[near]):
        sel = np.flatnonzero((run == r) & near)
        if sel.size * step < SWAY_RUN_S:
            continue
        d = np.unwrap(delta[sel])
        d = d - np.polyval(np.polyfit(grid[sel], d, 1), grid[sel])
        lat[sel] = np.hypot(ve[sel], vn[sel]) * np.sin(d)
        # the same line out of the turn's share, so that the slope compares like with like
        turn[sel] -= np.polyval(np.polyfit(grid[sel], turn[sel], 1), grid[sel])
    have = np.isfinite(lat)
    out["seconds"] = float(have.sum() * step)
    if out["seconds"] < SWAY_MIN_S:
        out["method"] = f"under {SWAY_MIN_S:g} s of unbroken moving track"
        return math.nan, math.nan, out
    y = lat[have]
    x = turn[have]
    lead = float(np.sum(x * y) / np.sum(x * x)) if np.sum(x * x) > 0.0 else 0.0
    rest = np.zeros(grid.size)
    rest[have] = y - lead * x
    var = float(np.mean(rest[have] ** 2))
    # τ: the autocorrelation's integral up to its first zero (the integral time scale; it
    # leaves out a swing back's negative lobe, so S errs high)
    tau = 0.5 * step
    crossed = False
    for k in range(1, min(int(SWAY_RUN_S / step), grid.size - 1)):
        both = have[:-k] & have[k:]
        rho = float(np.mean(rest[:-k][both] * rest[k:][both]) / var) if both.sum() > 10 else 0.0
        if rho <= 0.0:
            crossed = True
            break
        tau += rho * step
    # what does not decorrelate within a run (a slow sway, or a drift the line missed: a
    # wandering bias, a changed grip) keeps the integral so far: a weak constraint, not a
    # white one that claims to know it
    out["decorrelated"] = crossed
    speed = float(np.median(np.hypot(vn[have], ve[have])))
    out.update(
        method="sway from the gyro's heading against the course",
        turn_slope_s=lead,
        sideways_mps=float(np.std(y)),
        sway_mps=var**0.5,
        tau_s=tau,
        speed_mps=speed,
    )
    return math.sqrt(2.0 * var * tau / update_dt_s), -lead * speed, out
