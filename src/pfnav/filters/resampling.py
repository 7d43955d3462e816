"""Resampling schemes (Douc & Cappé 2005), compiled, O(N) except multinomial (O(N log N)).

Each takes normalised weights ``w`` (shape (N,), summing to 1) and ``N`` uniforms ``u`` in
[0, 1) and returns ancestor indices, shape (N,), sorted ascending. All four are unbiased: the
expected number of copies of particle ``i`` is ``N·w_i``; they differ in variance
(systematic ≤ stratified ≤ residual ≤ multinomial, in practice). Passing the uniforms in, rather
than drawing them inside, keeps the random stream of a run independent of the scheme's needs.
"""

from __future__ import annotations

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
