"""The consistency monitor (3-D filters; :func:`consistency_summary` for the 1-D model):
each aiding kind's normalised innovation squared (NIS) over sliding windows, and the noise
scales the filter learnt (:func:`vb_update
<pfnav.models.strapdown.vb_update>`), for ``summary.json`` (``consistency``,
``gnss_sigma_factor``), the solution's columns and the report.

A consistent filter's NIS per degree of freedom has mean 1; a window's sum over r rows is
χ²(r) if the innovations are white, so the share of windows outside the χ² 95 % band says how
often the filter's own σ mis-states what its aiding shows (high: too confident; low: too
cautious). Pseudo-measurements at 10 Hz (NHC, ZUPT) are correlated from one update to the
next, so their windows leave the band more often than 5 % even when their mean is right: the
mean NIS/dof is the figure to read there."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import chdtri

from pfnav.models.strapdown import KIND_DOF, KIND_NAMES, KIND_POS_H, KIND_POS_V, KIND_VEL_H
from pfnav.pipeline.types import InsSolution

WINDOW_S = 30.0  # the monitor's window: a few dozen fixes at 1 Hz, short against a drive


def _windows(t: np.ndarray, nis: np.ndarray, window_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Each non-overlapping ``window_s`` window's NIS sum and rows of one kind (outputs'
    ``nis`` (K, 2)); windows with no rows are left out."""
    if t.size == 0:
        return np.zeros(0), np.zeros(0)
    b = np.floor((t - t[0]) / window_s).astype(int)
    sums = np.bincount(b, weights=nis[:, 0])
    rows = np.bincount(b, weights=nis[:, 1])
    ok = rows > 0.5
    return sums[ok], rows[ok]


def trailing_nis(
    t: np.ndarray, nis: np.ndarray, window_s: float = WINDOW_S
) -> tuple[np.ndarray, np.ndarray]:
    """The NIS per degree of freedom over the trailing ``window_s`` seconds at each output
    time, and the rows (degrees of freedom) it is over, from each output's NIS and rows
    (K, 2); 0 and 0 where the window holds no update (a solution's columns are finite)."""
    c_s = np.concatenate([[0.0], np.cumsum(nis[:, 0])])
    c_r = np.concatenate([[0.0], np.cumsum(nis[:, 1])])
    lo = np.searchsorted(t, t - window_s, side="right")
    hi = np.arange(1, t.size + 1)
    r = np.maximum(c_r[hi] - c_r[lo], 0.0)
    per_dof = np.where(r > 0.5, (c_s[hi] - c_s[lo]) / np.maximum(r, 0.5), 0.0)
    return per_dof, np.where(r > 0.5, r, 0.0)


def consistency(sol: InsSolution, downweighted: int, window_s: float = WINDOW_S) -> dict:
    """The ``consistency`` section: per aiding kind the updates, the mean NIS per degree of
    freedom, the share of ``window_s`` windows outside the χ² 95 % band of their rows, the
    learnt σ factor (final, min, max) and, for the fixes' positions, those down-weighted."""
    out: dict = {"window_s": window_s}
    if sol.nis is None or sol.sigma_factor is None:
        return out
    for kd, name in enumerate(KIND_NAMES):
        nis = sol.nis[:, kd]
        rows = float(nis[:, 1].sum())
        if rows <= 0.0:
            continue
        sums, r = _windows(sol.t, nis, window_s)
        lo, hi = chdtri(r, 0.975), chdtri(r, 0.025)  # χ² quantiles 2.5 %, 97.5 %
        outside = float(np.mean((sums < lo) | (sums > hi))) if sums.size else None
        sf = sol.sigma_factor[:, kd]
        entry = {
            "updates": int(round(rows / KIND_DOF[kd])),
            "nis_per_dof": float(nis[:, 0].sum() / rows),
            "windows": int(sums.size),
            "windows_outside_chi2_95": outside,
            "sigma_factor_final": float(sf[-1]),
            "sigma_factor_min": float(sf.min()),
            "sigma_factor_max": float(sf.max()),
        }
        if kd == KIND_POS_H:
            entry["downweighted"] = int(downweighted)
        out[name] = entry
    return out


def consistency_summary(
    t: np.ndarray,
    nis: np.ndarray,
    dof: int = 1,
    window_s: float = WINDOW_S,
    downweighted: int = 0,
    sigma_factor: np.ndarray | None = None,
) -> dict:
    """The 1-D model's ``consistency`` entry of one aiding kind (the keys the 3-D entries
    of :func:`consistency` have): ``updates``, ``nis_per_dof``, the share
    of windows of ``window_s`` [s] (back to back, from the first update) whose mean NIS per
    degree of freedom lies outside the two-sided 95 % band of χ²_{n·dof}/(n·dof) for their n
    updates (``windows_outside_chi2_95``, with ``windows``), the σ factor the NIS asks for
    (√ of the windows' mean NIS per dof: final, min, max — what covariance matching would
    scale the declared σ by) and, ``sigma_factor`` given (the factor applied per update),
    the applied one's final/min/max (else 1: none applied), and the updates
    ``downweighted``. ``t`` [s] and ``nis`` per update; NaN entries (no update) are left
    out."""
    ok = np.isfinite(nis) & np.isfinite(t)
    t, nis = np.asarray(t, float)[ok], np.asarray(nis, float)[ok]
    out: dict = {"updates": int(nis.size), "dof": int(dof), "window_s": float(window_s)}
    if nis.size == 0:
        return out | {"nis_per_dof": math.nan, "windows": 0, "downweighted": downweighted}
    k = np.floor((t - t[0]) / window_s).astype(np.int64)
    n = np.bincount(k)
    s = np.bincount(k, weights=nis)
    has = n > 0
    n, mean = n[has], s[has] / n[has] / dof
    lo = chdtri(n * dof, 0.975) / (n * dof)  # the χ² 2.5 % quantile
    hi = chdtri(n * dof, 0.025) / (n * dof)
    factor = np.sqrt(mean)
    out |= {
        "nis_per_dof": float(nis.mean() / dof),
        "windows": int(n.size),
        "windows_outside_chi2_95": float(np.mean((mean < lo) | (mean > hi))),
        "nis_sigma_factor_final": float(factor[-1]),
        "nis_sigma_factor_min": float(factor.min()),
        "nis_sigma_factor_max": float(factor.max()),
    }
    sf = np.ones(1) if sigma_factor is None else np.asarray(sigma_factor, float)[ok]
    out |= {
        "sigma_factor_final": float(sf[-1]),
        "sigma_factor_min": float(sf.min()),
        "sigma_factor_max": float(sf.max()),
        "downweighted": int(downweighted),
    }
    return out


def gnss_sigma_factor(sol: InsSolution) -> dict | None:
    """The fixes' reported σ as the filter calibrated it. Per kind (horizontal and vertical
    position, horizontal velocity) the learnt factor √λ̂ on the σ its rows take, median over
    the run and final (``on_rows``); for the horizontal position also the factor on the
    receiver's reported σ (``on_reported``: the σ the filter ends up using, √(σ_gm² + λ̂ σ_w²)
    with its Gauss–Markov and white parts, over the reported median; > 1: the reported σ is
    optimistic for what the fusion can follow, < 1: pessimistic). None without records."""
    if sol.sigma_factor is None or sol.nis is None:
        return None
    out: dict = {}
    kinds = ((KIND_POS_H, "position_h"), (KIND_POS_V, "position_v"), (KIND_VEL_H, "velocity_h"))
    for kd, key in kinds:
        used = np.cumsum(sol.nis[:, kd, 1]) > 0  # from the first update of the kind on
        if not used.any():
            continue
        sf = sol.sigma_factor[used, kd]
        out[key] = {"median": float(np.median(sf)), "final": float(sf[-1])}
    split = sol.info.get("gnss_sigma_split") or {}
    rep = split.get("reported_median_m")
    if "position_h" in out and rep:
        gm, white = split["gm_m"], split["white_median_m"]
        on = {k: math.hypot(gm, v * white) / rep for k, v in out["position_h"].items()}
        out["on_reported"] = {**on, **split}
    return out or None


def sigma_factor_text(f: dict | None) -> str | None:
    """One line on the fixes' σ: "the fixes' σ looks 3.1× pessimistic", from
    :func:`gnss_sigma_factor`'s horizontal position (its median, on the reported σ where the
    fixes report one)."""
    if f and "position" in f and "position_h" not in f:  # the 1-D model's along-track row
        f = {"position_h": f["position"]}
    if not f or "position_h" not in f:
        return None
    m = f.get("on_reported", f["position_h"])["median"]
    if 0.9 <= m <= 1.1:
        return f"the fixes' σ looks right (×{m:.2f})"
    if m < 1.0:
        return f"the fixes' σ looks {1.0 / m:.1f}× pessimistic (the filter uses ×{m:.2f})"
    return f"the fixes' σ looks {m:.1f}× optimistic (the filter uses ×{m:.2f})"
