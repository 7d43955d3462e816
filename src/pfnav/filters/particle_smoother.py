"""The along-track particle filter's smoother: ancestral lines, the Kalman part smoothed on each.

Given its sampled path (acceleration, bias, scale factor), a particle's position, velocity and
GNSS error are linear and Gaussian, and the matrices of that linear part are the same for every
particle (one covariance serves the cloud, :func:`~pfnav.models.along_track.
gnss_update_particles`). The smoothed posterior of step k is then a mixture over the particles
j alive at k:

    p(x_k | all data) ≈ Σ_j W_k(j) · N(m_k(j) + δ_k(j), Pˢ_k),

- ``W_k(j)``, the *smoothing weight*: the final weight of every particle whose ancestral line
  passes through j (genealogy tracing, Kitagawa 1996). The PF resamples rarely (when the ESS
  falls under half N; on the paper's drive a handful of times in 150 s), so the lines stay
  distinct through an outage and the first fix after it weighs every hypothesis that bridged it.
- ``m_k(j) + δ_k(j)``, the particle's Kalman mean smoothed along its line by the
  Rauch–Tung–Striebel recursion, and ``Pˢ_k`` the smoothed covariance. Because the covariance
  is shared, so is the RTS gain C_k = P_k Fᵀ (P⁻_{k+1})⁺, and the correction obeys
  δ_k = C_k (δ_{k+1} + Kν_{k+1}) with Kν the particle's own update increment at a fix: one
  3×3 product per step for the whole cloud, the particles' innovations only at fixes.

The backward pass (:func:`pf_backward`) runs over what the forward kernel recorded — per fix
the shared covariance, gain and each particle's innovation; per step the covariance before the
motion; per resampling the ancestors — and keeps, per particle, the weight-summed correction
D(j) = Σ_{lines through j} w·δ. Between fixes and resamplings D only moves by the shared
products, so it is stored at those *anchors* alone, with each step's product from its anchor.
The forward filter is then replayed with the same random stream (bit-identical particles) and
each step's smoothed moments are formed from the particles, their anchors and the products
(:func:`smoothed_step`). Memory is therefore per fix N + 3 numbers (innovations, anchors) and
per step a few 3×3 matrices, never the particles of every step.

Approximations, each stated where it is made: the spread of the corrections among the lines
through one particle is left out of the mixture variance (those lines differ only after a
resampling split, and the backward products shrink what differs); roughening's jitter is part
of the forward means; a re-seed or an outlier release of the divergence monitor ends the
smoothing there (the correction restarts from zero), as the mean moves it makes are no
model's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.models.along_track import CV_D, CV_V, A, B, D, S, V, linear_part_matrices


def heaviest_lines(
    log_w: np.ndarray, max_lines: int = 16, weight_share: float = 0.999
) -> tuple[np.ndarray, np.ndarray]:
    """The final particles whose ancestral lines the RBPFs' smoothers follow: the heaviest,
    as many as hold ``weight_share`` of the final weight (log-domain ``log_w``), at most
    ``max_lines``; returns their indices and their weights renormalised."""
    w = np.exp(log_w - log_w.max())
    w /= w.sum()
    order = np.argsort(-w, kind="stable")
    m = int(min(max_lines, np.searchsorted(np.cumsum(w[order]), weight_share) + 1))
    return order[:m], w[order[:m]] / w[order[:m]].sum()


def new_records(steps: int, fixes: int, particles: int) -> tuple:
    """The record arrays :func:`pfnav.filters.particle.pf_steps` fills for :func:`pf_backward`
    over a block of ``steps`` IMU samples and ``fixes`` fixes: per fix the shared covariance
    before the GNSS error's move, (β_e, σ_e), the gain, every particle's innovation and a
    re-seed flag; per step the covariance before the motion and the resampling slot (−1:
    none); the ancestors of each resampling (room for one per step: the pages are only
    touched when used) and their count."""
    return (
        np.empty((fixes, 3, 3)),
        np.empty((fixes, 2)),
        np.empty((fixes, 3)),
        np.empty((fixes, particles)),
        np.zeros(fixes, dtype=np.bool_),
        np.empty((steps, 3, 3)),
        np.full(steps, -1, dtype=np.int64),
        np.empty((steps, particles), dtype=np.int64),
        np.zeros(1, dtype=np.int64),
    )


def no_smoothing(particles: int) -> tuple:
    """The ``smooth`` argument of :func:`pfnav.filters.particle.pf_steps` on a forward run."""
    return (
        np.empty((0, 3, 3)),
        np.empty(0, dtype=np.int64),
        np.empty((0, 3)),
        np.empty((0, particles)),
        np.empty((0, particles, 3)),
        np.empty((0, 5)),
        np.empty((0, 5)),
    )


@njit(cache=True)
def _rts_gain(p: np.ndarray, f: np.ndarray, q: np.ndarray) -> tuple:
    """C = P Fᵀ (F P Fᵀ + Q)⁺ and P⁻ = F P Fᵀ + Q (a pseudo-inverse: before the first fix the
    GNSS error, and with sampled positions position and velocity, have no variance)."""
    pm = f @ p @ f.T + q
    return p @ f.T @ np.linalg.pinv(pm), pm


@njit(cache=True)
def _materialise(psi: np.ndarray, anchor_d: np.ndarray, out: np.ndarray) -> None:
    for i in range(anchor_d.shape[0]):
        for r in range(3):
            out[i, r] = psi[r, 0] * anchor_d[i, 0] + psi[r, 1] * anchor_d[i, 1]
            out[i, r] += psi[r, 2] * anchor_d[i, 2]


@njit(cache=True)
def pf_backward(
    fx_p: np.ndarray,
    fx_par: np.ndarray,
    fx_g: np.ndarray,
    fx_nu: np.ndarray,
    fx_break: np.ndarray,
    mo_p: np.ndarray,
    dt: np.ndarray,
    fixes_in_step: np.ndarray,
    res_slot: np.ndarray,
    res_idx: np.ndarray,
    theta: np.ndarray,
    w_end: np.ndarray,
    p_end: np.ndarray,
    psi_out: np.ndarray,
    anchor_out: np.ndarray,
    var_out: np.ndarray,
    anc_w: np.ndarray,
    anc_d: np.ndarray,
) -> int:
    """The backward pass over a whole run's records, last step to first (see the module's
    docstring). ``w_end`` are the final normalised weights and ``p_end`` the final shared
    covariance. Fills, per step k (its output: after the motion, before any resampling),
    ``psi_out[k]`` (the product that carries the anchor's corrections to k), ``anchor_out[k]``
    and ``var_out[k]`` (the diagonal of Pˢ_k); and the anchors ``anc_w`` (smoothing weights)
    and ``anc_d`` (weight-summed corrections, m, m/s, m). Returns the number of anchors."""
    n = w_end.size
    f = np.zeros((3, 3))
    q = np.zeros((3, 3))
    w = w_end.copy()
    d_now = np.zeros((n, 3))
    psi = np.eye(3)
    ps = p_end.copy()
    a = 0
    anc_w[0] = w
    anc_d[0] = 0.0
    j = fx_p.shape[0]
    for k in range(dt.size - 1, -1, -1):
        r = res_slot[k]
        if r >= 0:
            # back across a resampling: a particle's weight and correction are the sums of
            # its copies' (the copies carry its Kalman mean unchanged)
            _materialise(psi, anc_d[a], d_now)
            w_b = np.zeros(n)
            d_b = np.zeros((n, 3))
            for i in range(n):
                src = res_idx[r, i]
                w_b[src] += w[i]
                for m in range(3):
                    d_b[src, m] += d_now[i, m]
            w = w_b
            a += 1
            anc_w[a] = w
            anc_d[a] = d_b
            psi = np.eye(3)
        psi_out[k] = psi
        anchor_out[k] = a
        for m in range(3):
            var_out[k, m] = max(ps[m, m], 0.0)
        # back across the step's motion
        p = mo_p[k]
        linear_part_matrices(True, dt[k], 0.0, theta, p[CV_D, CV_D] <= 0.0, f, q)
        c, pm = _rts_gain(p, f, q)
        psi = c @ psi
        ps = p + c @ (ps - pm) @ c.T
        # back across the step's fixes, last first: the update, then the GNSS error's move
        for _ in range(fixes_in_step[k]):
            j -= 1
            _materialise(psi, anc_d[a], d_now)
            if fx_break[j]:
                d_now[:, :] = 0.0
            else:
                for i in range(n):
                    for m in range(3):
                        d_now[i, m] += w[i] * fx_g[j, m] * fx_nu[j, i]
            a += 1
            anc_w[a] = w
            anc_d[a] = d_now
            psi = np.eye(3)
            p = fx_p[j]
            linear_part_matrices(False, fx_par[j, 0], fx_par[j, 1], theta, False, f, q)
            c, pm = _rts_gain(p, f, q)
            if fx_break[j]:
                ps = pm.copy()  # smoothing restarts at a re-seed: nothing after it reaches back
            psi = c @ psi
            ps = p + c @ (ps - pm) @ c.T
    return a + 1


@njit(cache=True)
def smoothed_step(x: np.ndarray, smooth: tuple, k: int) -> None:
    """The smoothed mean and standard deviation of [d, v, a, b, S] at step k into
    ``smooth``'s outputs, from the replayed particles ``x`` (N, 6) and the backward pass's
    anchors: position and velocity as the mixture of the particles' smoothed Kalman means
    with the shared smoothed covariance, the sampled states weighed by the smoothing
    weights (the smoothed covariance is the backward pass's, not the replay's)."""
    psi_all, anchor, var, anc_w, anc_d, out_mean, out_std = smooth
    a = anchor[k]
    w = anc_w[a]
    dd = anc_d[a]
    psi = psi_all[k]
    n = x.shape[0]
    for col, cv in ((D, CV_D), (V, CV_V)):
        mu = 0.0
        for i in range(n):
            mu += w[i] * x[i, col] + psi[cv, 0] * dd[i, 0] + psi[cv, 1] * dd[i, 1]
            mu += psi[cv, 2] * dd[i, 2]
        spread = 0.0
        for i in range(n):
            if w[i] > 0.0:
                corr = psi[cv, 0] * dd[i, 0] + psi[cv, 1] * dd[i, 1] + psi[cv, 2] * dd[i, 2]
                dev = x[i, col] + corr / w[i] - mu
                spread += w[i] * dev * dev
        out_mean[k, col] = mu
        out_std[k, col] = math.sqrt(spread + var[k, cv])
    for col in (A, B, S):
        mu = 0.0
        for i in range(n):
            mu += w[i] * x[i, col]
        spread = 0.0
        for i in range(n):
            dev = x[i, col] - mu
            spread += w[i] * dev * dev
        out_mean[k, col] = mu
        out_std[k, col] = math.sqrt(spread)
