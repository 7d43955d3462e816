"""Scores of an estimate against a truth trajectory."""

from __future__ import annotations

import numpy as np


def rmse(err: np.ndarray) -> float:
    """Root-mean-square of an error series (its unit)."""
    return float(np.sqrt(np.mean(np.square(err))))


def coverage(err: np.ndarray, std: np.ndarray, k: float = 2.0) -> float:
    """Fraction of samples whose truth lies within mean ± k·σ."""
    return float(np.mean(np.abs(err) <= k * std))


def truth_at(t: np.ndarray, truth_t: np.ndarray, truth_x: np.ndarray) -> np.ndarray:
    """Truth linearly interpolated to the times ``t`` (NaN outside the truth's span)."""
    out = np.interp(t, truth_t, truth_x)
    out[(t < truth_t[0]) | (t > truth_t[-1])] = np.nan
    return out
