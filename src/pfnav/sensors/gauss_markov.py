"""First-order Gauss–Markov processes, the error model of MEMS biases and GNSS errors.

A first-order Gauss–Markov (GM) process with stationary standard deviation ``sigma`` and
correlation time ``tau`` is, discretised exactly over a step ``dt``::

    x[k+1] = beta * x[k] + sigma * sqrt(1 - beta**2) * w[k],   beta = exp(-dt / tau)

with ``w`` standard normal. This is the *standard* form. The paper's eq. (2) prints
``b[k+1] = beta * b[k] + (1 / b[k]) * w[k]``, which would divide by a bias near zero; we read
the ``1/b_k`` as an extraction artefact of the printed equation and use the form above, which
keeps the paper's ``beta`` in ``[0.9, 1]`` (at 100 Hz and ``tau`` = 200 s, beta = 0.99995).

``tau = inf`` gives ``beta = 1`` and no driving noise (a constant); a random walk is a separate
model (see :func:`random_walk_sigma`).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def gm_coefficients(dt: float, sigma: float, tau: float) -> tuple[float, float]:
    """Exact discretisation of a first-order Gauss–Markov process over ``dt``.

    Parameters
    ----------
    dt : float
        Step in seconds (``>= 0``).
    sigma : float
        Stationary standard deviation, in the unit of the process.
    tau : float
        Correlation time in seconds; ``inf`` makes the process a constant.

    Returns
    -------
    beta, drive_sigma : float
        ``x[k+1] = beta * x[k] + drive_sigma * w``.
    """
    if not np.isfinite(tau):
        return 1.0, 0.0
    beta = np.exp(-dt / tau)
    return beta, sigma * np.sqrt(max(1.0 - beta * beta, 0.0))


def simulate_gauss_markov(
    t_s: np.ndarray,
    sigma: float,
    tau_s: float,
    rng: np.random.Generator,
    x0: float | None = None,
) -> np.ndarray:
    """Sample a stationary Gauss–Markov process at the (possibly irregular) times ``t_s``.

    The exact recursion runs in compiled code, so it is exact for any sampling.

    Parameters
    ----------
    t_s : ndarray, shape (K,)
        Strictly increasing sample times in seconds.
    sigma, tau_s : float
        Stationary standard deviation and correlation time (s).
    rng : numpy.random.Generator
        Source of the driving noise.
    x0 : float, optional
        Initial value; drawn from the stationary law N(0, sigma²) when omitted.
    """
    t_s = np.asarray(t_s, dtype=float)
    n = t_s.size
    if n == 0:
        return np.empty(0)
    start = rng.normal(0.0, sigma) if x0 is None else float(x0)
    w = rng.standard_normal(n - 1)
    if sigma == 0.0:
        return np.full(n, start)
    dt = np.diff(t_s)
    return _gm_recursion(start, dt, w, sigma, tau_s)


@njit(cache=True)
def _gm_recursion(x0: float, dt: np.ndarray, w: np.ndarray, sigma: float, tau: float) -> np.ndarray:
    out = np.empty(dt.size + 1)
    out[0] = x0
    for k in range(dt.size):
        beta, drive = gm_coefficients(dt[k], sigma, tau)
        out[k + 1] = beta * out[k] + drive * w[k]
    return out


def random_walk_sigma(dt: float, density: float) -> float:
    """Standard deviation of a random-walk increment over ``dt`` for a noise ``density``/√s."""
    return density * np.sqrt(dt)
