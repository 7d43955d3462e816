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
