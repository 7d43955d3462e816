"""Resampling schemes (Douc & Cappé 2005), compiled, O(N) except multinomial (O(N log N)).

Each takes normalised weights ``w`` (shape (N,), summing to 1) and ``N`` uniforms ``u`` in
[0, 1) and returns ancestor indices, shape (N,), sorted ascending. All four are unbiased: the
expected number of copies of particle ``i`` is ``N·w_i``; they differ in variance
(systematic ≤ stratified ≤ residual ≤ multinomial, in practice). Passing the uniforms in, rather
than drawing them inside, keeps the random stream of a run independent of the scheme's needs.

:func:`resample_and_roughen` is the one resample-and-roughen step of every particle filter on
the along-track model (the PF's sampled columns, the RBPF's scale factor): Gordon's roughening
or Liu & West's kernel shrinkage, as its docstring says.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

RESAMPLERS: tuple[str, ...] = ("systematic", "stratified", "multinomial", "residual")
RESAMPLER_CODES: dict[str, int] = {name: i for i, name in enumerate(RESAMPLERS)}


@njit(cache=True)
def _inverse_cdf(w: np.ndarray, points: np.ndarray, out: np.ndarray) -> None:
    """Ancestors for ascending ``points`` in [0, 1) against the cumulative weights of ``w``."""
    n = w.size
    m = points.size
    j = 0
    cum = w[0]
    for i in range(m):
        p = points[i]
        while p >= cum and j < n - 1:
            j += 1
            cum += w[j]
        out[i] = j


@njit(cache=True)
def systematic(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Systematic resampling: one uniform, points (u₀ + i)/N (the paper's choice)."""
    n = w.size
    pts = (u[0] + np.arange(n)) / n
    out = np.empty(n, dtype=np.int64)
    _inverse_cdf(w, pts, out)
    return out


@njit(cache=True)
def stratified(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Stratified resampling: one uniform per stratum, points (u_i + i)/N."""
    n = w.size
    pts = (u[:n] + np.arange(n)) / n
    out = np.empty(n, dtype=np.int64)
    _inverse_cdf(w, pts, out)
    return out


@njit(cache=True)
def multinomial(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Multinomial resampling: N independent draws from the weights."""
    n = w.size
    pts = np.sort(u[:n])
    out = np.empty(n, dtype=np.int64)
    _inverse_cdf(w, pts, out)
    return out


@njit(cache=True)
def residual(w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Residual resampling: floor(N·w_i) copies of each particle, the rest multinomially
    from the residual weights."""
    n = w.size
    out = np.empty(n, dtype=np.int64)
    nw = n * w
    counts = np.floor(nw).astype(np.int64)
    k = 0
    for i in range(n):
        for _ in range(counts[i]):
            out[k] = i
            k += 1
    rest = n - k
    if rest > 0:
        res = nw - counts
        res = res / res.sum()
        pts = np.sort(u[:rest])
        tail = np.empty(rest, dtype=np.int64)
        _inverse_cdf(res, pts, tail)
        out[k:] = tail
        out.sort()
    return out


@njit(cache=True)
def resample(code: int, w: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Dispatch on a scheme code from :data:`RESAMPLER_CODES`."""
    if code == 0:
        return systematic(w, u)
    if code == 1:
        return stratified(w, u)
    if code == 2:
        return multinomial(w, u)
    return residual(w, u)


@njit(cache=True)
def draw_ancestors(code: int, w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Ancestor indices for normalised weights ``w``, drawing the uniforms the scheme needs
    (one for systematic, N for the others) from ``rng``."""
    n = w.size
    n_unif = 1 if code == 0 else n
    u = np.empty(n_unif)
    for i in range(n_unif):
        u[i] = rng.random()
    return resample(code, w, u)


ROUGHEN_OFF, ROUGHEN_GORDON, ROUGHEN_LIU_WEST = 0, 1, 2


def liu_west_coefficients(discount: float) -> tuple[float, float]:
    """Liu & West's (2001) shrinkage ``a = (3δ − 1)/(2δ)`` and jitter ``h² = 1 − a²`` for a
    discount factor δ in (1/3, 1] (δ = 1: no jitter; their suggested range 0.95–0.99)."""
    a = (3.0 * discount - 1.0) / (2.0 * discount)
    return a, 1.0 - a * a


@njit(cache=True)
def _psd_factor(c: np.ndarray) -> np.ndarray:
    """L with L Lᵀ = C for a symmetric positive semi-definite C (eigen-decomposition, so a
    direction without variance — a state held fixed — gets none, instead of a failure)."""
    lam, q = np.linalg.eigh(c)
    out = np.empty_like(q)
    for j in range(lam.size):
        s = math.sqrt(max(lam[j], 0.0))
        for i in range(lam.size):
            out[i, j] = q[i, j] * s
    return out


@njit(cache=True)
def resample_and_roughen(
    x: np.ndarray,
    w: np.ndarray,
    rough_cols: np.ndarray,
    scheme: int,
    kernel: int,
    rough_k: float,
    shrink_a: float,
    couple_src: int,
    couple_dst: int,
    couple_gain: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Resample the rows of ``x`` (N, C) in place by the normalised weights ``w`` and roughen
    the columns ``rough_cols`` (the d sampled states; the other columns are sufficient
    statistics — Kalman means — that travel with their particle). Returns the ancestors: row
    i is now a copy of old row ``idx[i]`` (the caller copies whatever else a particle carries,
    and resets its weights to 1/N).

    ``kernel``:

    - :data:`ROUGHEN_OFF`: resampling only.
    - :data:`ROUGHEN_GORDON`: Gordon, Salmond & Smith (1993): every roughened column j of
      every copy gets independent jitter N(0, σ_j²), σ_j = K·E_j·N^(−1/d), K = ``rough_k``,
      E_j the range (max − min) of column j over the resampled copies and d = the number of
      roughened columns: the dimension of the space the particles sample (3, (a, b, S), in the
      PF with Kalman-mean positions; 5 with sampled positions; 1, S, in the RBPF). N points
      spread over a d-dimensional box lie about E·N^(−1/d) apart per axis, so that is the gap
      the jitter fills; the columns that are Kalman means are no sampled dimension. It adds
      σ_j² of variance at every resampling.
    - :data:`ROUGHEN_LIU_WEST`: Liu & West's (2001) kernel shrinkage: each copy is pulled
      towards the cloud's *weighted* mean μ before resampling and jittered with the weighted
      covariance V before resampling (full, over the roughened columns, so correlations are
      kept): x ← a·x + (1 − a)·μ + h·L·z, L Lᵀ = V, z ~ N(0, I), a = ``shrink_a`` and
      h² = 1 − a² (:func:`liu_west_coefficients`). A resampled copy has mean μ and
      covariance V in expectation, so the roughened cloud has mean a·μ + (1 − a)·μ = μ and
      covariance a²·V + h²·V = V: roughening adds no variance, however often it runs.

    With either kernel the whole move of column ``couple_src`` (Gordon: its jitter; Liu–West:
    its shrinkage toward μ and its jitter) is also added, times ``couple_gain``, to column
    ``couple_dst`` (the model's ``ROUGHEN_COUPLING``: a state and
    the sufficient statistic that must move with it)."""
    n = x.shape[0]
    m = rough_cols.size
    liu_west = kernel == ROUGHEN_LIU_WEST and n > 1 and m > 0 and shrink_a < 1.0
    mu = np.zeros(m)
    cov = np.zeros((m, m))
    if liu_west:
        # the weighted moments of the cloud before resampling: what the kernel preserves
        for c in range(m):
            j = rough_cols[c]
            for i in range(n):
                mu[c] += w[i] * x[i, j]
        for i in range(n):
            for c in range(m):
                dc = x[i, rough_cols[c]] - mu[c]
                for c2 in range(c + 1):
                    cov[c, c2] += w[i] * dc * (x[i, rough_cols[c2]] - mu[c2])
        for c in range(m):
            for c2 in range(c):
                cov[c2, c] = cov[c, c2]
    idx = draw_ancestors(scheme, w, rng)
    x[:, :] = x[idx].copy()
    if kernel == ROUGHEN_GORDON and rough_k > 0.0 and n > 1 and m > 0:
        scale = rough_k * n ** (-1.0 / m)
        for c in range(m):
            j = rough_cols[c]
            lo = x[0, j]
            hi = x[0, j]
            for i in range(n):
                lo = min(lo, x[i, j])
                hi = max(hi, x[i, j])
            sig = scale * (hi - lo)
            if sig <= 0.0:
                continue
            for i in range(n):
                step = sig * rng.standard_normal()
                if j == couple_src:
                    x[i, couple_dst] += couple_gain * step
                x[i, j] += step
    elif liu_west:
        a = shrink_a
        low = _psd_factor(cov) * math.sqrt(max(1.0 - a * a, 0.0))
        z = np.empty(m)
        for i in range(n):
            for c in range(m):
                z[c] = rng.standard_normal()
            for c in range(m):
                j = rough_cols[c]
                new = a * x[i, j] + (1.0 - a) * mu[c]
                for c2 in range(m):
                    new += low[c, c2] * z[c2]
                if j == couple_src:
                    x[i, couple_dst] += couple_gain * (new - x[i, j])
                x[i, j] = new
    return idx
