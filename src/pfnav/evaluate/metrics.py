"""Scores of an estimate against a truth trajectory."""

from __future__ import annotations

import numpy as np


def rmse(err: np.ndarray) -> float:
    """Root-mean-square of an error series (its unit)."""
    return float(np.sqrt(np.mean(np.square(err))))


def coverage(err: np.ndarray, std: np.ndarray, k: float = 2.0) -> float:
    """Fraction of samples whose truth lies within mean ± k·σ."""
    return float(np.mean(np.abs(err) <= k * std))


def coverage_interval(u: np.ndarray, inside: np.ndarray, z: float = 1.959964) -> dict:
    """How sure one log's coverage is. ``inside`` says per sample whether the error lay in
    the 95 % region, ``u`` the error's probability under the filter's own law (the χ²
    CDF of its normalised square: uniform for an honest filter). Successive samples are
    not independent — a slow GNSS error keeps a run inside, or outside, for tens of
    seconds — so the share inside counts only as many samples as the errors' integrated
    autocorrelation time leaves (``independent``: N / (1 + 2 Σ ρ_k), summed to the first
    ρ_k ≤ 0); Wilson's score interval at ``z`` over that many is the coverage's interval
    (``low``, ``high``). A 134 s walk whose 2 m GNSS error decorrelates over a minute holds
    a handful: its coverage of 0.998 is then consistent with 0.95."""
    # an error no probability can be given (a singular or infinite σ) is one beyond any
    # region: the far tail
    u = np.where(np.isfinite(u), np.asarray(u, float), 1.0)
    n = int(u.size)
    if n < 2:
        return {"independent": float(n), "low": 0.0, "high": 1.0}
    x = u - u.mean()
    m = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n]
    tau = float(n)  # a series that never varies says nothing of its independence: one sample
    if acf[0] > 0.0:
        rho = acf / acf[0]
        stop = np.flatnonzero(rho[1:] <= 0.0)
        k = int(stop[0]) + 1 if stop.size else n
        tau = 1.0 + 2.0 * float(np.sum(rho[1:k]))
    n_eff = max(1.0, n / max(tau, 1.0))
    p = float(np.mean(inside))
    d = 1.0 + z * z / n_eff
    mid = (p + z * z / (2.0 * n_eff)) / d
    half = z / d * np.sqrt(p * (1.0 - p) / n_eff + z * z / (4.0 * n_eff * n_eff))
    return {"independent": n_eff, "low": max(0.0, mid - half), "high": min(1.0, mid + half)}


def truth_at(t: np.ndarray, truth_t: np.ndarray, truth_x: np.ndarray) -> np.ndarray:
    """Truth linearly interpolated to the times ``t`` (NaN outside the truth's span)."""
    out = np.interp(t, truth_t, truth_x)
    out[(t < truth_t[0]) | (t > truth_t[-1])] = np.nan
    return out
