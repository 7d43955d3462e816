"""The posterior Cramér–Rao lower bound (Tichavský, Muravchik & Nehorai 1998) of a scenario's
sensors, for a stated reference process.

What it bounds. A PCRLB needs a motion model with a density: the gradient of the log of the
transition density enters the recursion. The simulator's motion (:mod:`pfnav.sim.drive1d`) has
none — a standing start at d = v = a = 0 exactly, then a handful of sin² acceleration pulses
with uniform parameters, the acceleration exactly zero between them — so no PCRLB exists for it
(its paths lie on a low-dimensional set; uniform parameters carry no Fisher information), and
its true minimum mean-square error lies *below* this bound: an estimator that knew the pulse form
could read the bias off every cruise. The bound is instead that of the **reference process**
:func:`simulate_reference` draws from, with the scenario's sensors:

- motion: the acceleration a random walk with the filters' jerk density ``[model]
  jerk_noise_density`` (in true units, no velocity noise), from d, v, a ~ N(0, the ``[model]``
  prior σ²) — the filters' own motion model;
- the simulator's true sensor errors (``[simulation]``): a turn-on bias and scale factor as
  constants — drawn from Gaussians of the simulator's uniform variance (a uniform density has
  no Fisher information) — plus their in-run Gauss–Markov parts; the accelerometer's white
  noise; the GNSS error a Gauss–Markov state plus white (or outlier-mixture) noise.

The accelerometer's information ``E[Hᵀ R⁻¹ H]``, ``H = [0, 0, 1 + s, 1, 1, a, a, 0]``, depends
on the true acceleration and scale factor; it is averaged over ``runs`` trajectories of
``process``: the reference process's own (``"reference"``: the PCRLB of that process exactly,
up to the Monte Carlo average — a floor under the mean-square error of any estimator on its
data, which ``benchmarks/bound_floor.py`` and ``tests/test_bound.py`` check), or the scenario's
(``"scenario"``, the default and what ``pfnav compare`` divides by: the reference process's
bound with the accelerometer read along the scenario's own trajectories, so that the scale
factor is as observable as on the scenario's data). On the scenario's data the latter is a
yardstick, not a floor: the simulated drive has less process noise than the random walk, and
less process noise lowers the floor, so a filter may come out under it (the smoothers on
``paper``: 0.95–0.99 of the smoothing bound; the forward filters 1.03–1.09 of the forward one).

State::

    z = [d, v, a, b0, b_gm, s0, s_gm, e]

The dynamics are linear and Gaussian, so the recursion is

    J_k = (F J_{k−1}⁻¹ Fᵀ + Q)⁻¹ + E[H_kᵀ R⁻¹ H_k],

the GNSS rows the same on every trajectory. A heavy-tailed GNSS error enters through the Fisher
information of its mixture density, which is below 1/σ².
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.config import PfnavConfig
from pfnav.sensors.gauss_markov import simulate_gauss_markov
from pfnav.sim.drive1d import SimulatedDrive, gnss_errors, simulate

N_BOUND = 8


def mixture_information(sigma: float, eps: float, sigma_out: float) -> float:
    """Fisher information (1/m²) of the location of N(0, σ²) mixed with ε·N(0, σ² + σ_o²)."""
    if eps <= 0.0:
        return 1.0 / sigma**2
    s2 = np.sqrt(sigma**2 + sigma_out**2)
    u = np.linspace(-12 * s2, 12 * s2, 400_001)
    g1 = np.exp(-0.5 * (u / sigma) ** 2) / (sigma * np.sqrt(2 * np.pi))
    g2 = np.exp(-0.5 * (u / s2) ** 2) / (s2 * np.sqrt(2 * np.pi))
    p = (1 - eps) * g1 + eps * g2
    dp = -(1 - eps) * g1 * u / sigma**2 - eps * g2 * u / s2**2
    integrand = np.where(p > 1e-300, dp * dp / np.maximum(p, 1e-300), 0.0)
    return float(np.sum(integrand) * (u[1] - u[0]))


@njit(cache=True)
def _record_bound(p, f, q, k, rec_p, rec_f, rec_q, rec_step, rec_n) -> None:
    i = rec_n[0]
    rec_p[i] = p
    rec_f[i] = f
    rec_q[i] = q
    rec_step[i] = k
    rec_n[0] = i + 1


@njit(cache=True)
def _smoothing_backward(rec_p, rec_f, rec_q, p_end, sm_var) -> None:
    """The smoothing bound: the information of the whole record (before and after each
    instant) is the block-tridiagonal joint information of the linear-Gaussian recursion
    above, whose marginal inverses the Rauch–Tung–Striebel covariance pass gives exactly:
    Pˢ = P⁺ + C (Pˢ − P⁻) Cᵀ, C = P⁺ Fᵀ (P⁻)⁻¹, last to first; the position and velocity
    variances per record into ``sm_var``."""
    ps = p_end.copy()
    for i in range(rec_p.shape[0] - 1, -1, -1):
        pp = rec_p[i]
        f = rec_f[i]
        p_minus = f @ pp @ f.T + rec_q[i]
        c = pp @ f.T @ np.linalg.pinv(p_minus)
        ps = pp + c @ (ps - p_minus) @ c.T
        ps = 0.5 * (ps + ps.T)
        sm_var[i, 0] = ps[0, 0]
        sm_var[i, 1] = ps[1, 1]


@njit(cache=True)
def _bound_recursion(
    p0: np.ndarray,
    dt: np.ndarray,
    acc_info: np.ndarray,
    fix_lo: np.ndarray,
    fix_hi: np.ndarray,
    fix_tau: np.ndarray,
    fix_dt: np.ndarray,
    gnss_info: float,
    q_a: float,
    bias_sigma: float,
    bias_tau: float,
    scale_sigma: float,
    scale_tau: float,
    e_sigma: float,
    e_tau: float,
    out_var: np.ndarray,
    rec_p: np.ndarray,
    rec_f: np.ndarray,
    rec_q: np.ndarray,
    rec_step: np.ndarray,
    rec_n: np.ndarray,
    p_end: np.ndarray,
) -> None:
    n = N_BOUND
    p = p0.copy()
    record = rec_p.shape[0] > 0
    for k in range(dt.size):
        for j in range(fix_lo[k], fix_hi[k]):
            if fix_dt[j] > 0.0:  # the GNSS error moves between fixes
                be = math.exp(-fix_dt[j] / e_tau)
                if record:
                    f = np.eye(n)
                    f[7, 7] = be
                    q = np.zeros((n, n))
                    q[7, 7] = e_sigma * e_sigma * (1.0 - be * be)
                    _record_bound(p, f, q, k, rec_p, rec_f, rec_q, rec_step, rec_n)
                for m in range(n):
                    p[7, m] *= be
                    p[m, 7] *= be
                p[7, 7] += e_sigma * e_sigma * (1.0 - be * be)
            tau = fix_tau[j]
            h = np.zeros(n)
            h[0] = 1.0
            h[1] = tau
            h[2] = 0.5 * tau * tau
            h[7] = 1.0
            ph = np.ascontiguousarray(p) @ h
            s = 1.0 / gnss_info + h @ ph
            p = p - np.outer(ph, ph) / s
        if dt[k] > 0.0:
            f = np.eye(n)
            d = dt[k]
            f[0, 1] = d
            f[0, 2] = 0.5 * d * d
            f[1, 2] = d
            bb = math.exp(-d / bias_tau)
            bs = math.exp(-d / scale_tau)
            f[4, 4] = bb
            f[6, 6] = bs
            q = np.zeros((n, n))
            q[2, 2] = q_a * d
            q[4, 4] = bias_sigma**2 * (1.0 - bb * bb)
            q[6, 6] = scale_sigma**2 * (1.0 - bs * bs)
            if record:
                _record_bound(p, f, q, k, rec_p, rec_f, rec_q, rec_step, rec_n)
            p = f @ np.ascontiguousarray(p) @ np.ascontiguousarray(f.T) + q
        # every accelerometer sample informs, the first too (the filters use it only to
        # start the clock; a floor must not leave out information an estimator could use)
        if acc_info[k, 3, 3] > 0.0:
            info = np.linalg.inv(p) + acc_info[k]
            p = np.linalg.inv(0.5 * (info + info.T))
        out_var[k, 0] = p[0, 0]
        out_var[k, 1] = p[1, 1]
    p_end[:, :] = p


def simulate_reference(cfg: PfnavConfig, seed: int = 1) -> SimulatedDrive:
    """A drive of the bound's reference process (see the module notes): the scenario's
    sensors, time grid and GNSS error, on a random-walk acceleration from the ``[model]``
    prior. The acceleration is held over each IMU step (the value sampled at its start), as
    the bound's transition has it, so positions at the fix times are exact. Deterministic for
    a given configuration and seed.

    Parameters
    ----------
    cfg : PfnavConfig
        ``simulation`` gives the sensors and the time grid, ``model`` the motion's jerk density
        (m/s³/√Hz) and the prior σ of d (m), v (m/s) and a (m/s²).
    seed : int

    Returns
    -------
    SimulatedDrive
        As :func:`pfnav.sim.drive1d.simulate` returns it (truth ``t, d, v, a, b, S``).
    """
    sc, md = cfg.simulation, cfg.model
    r_traj, r_imu, r_gnss = (
        np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(3)
    )
    n = int(math.floor(sc.duration_s * sc.imu_rate_hz)) + 1
    t = np.arange(n) / sc.imu_rate_hz
    dt = 1.0 / sc.imu_rate_hz
    a = md.prior_a_sigma * r_traj.standard_normal() + np.concatenate(
        [[0.0], np.cumsum(md.jerk_noise_density * math.sqrt(dt) * r_traj.standard_normal(n - 1))]
    )
    v0 = md.prior_v_sigma * r_traj.standard_normal()
    d0 = md.prior_d_sigma * r_traj.standard_normal()
    v = v0 + np.concatenate([[0.0], np.cumsum(a[:-1] * dt)])
    d = d0 + np.concatenate([[0.0], np.cumsum(v[:-1] * dt + 0.5 * a[:-1] * dt * dt)])
    # turn-on values from Gaussians of the simulator's uniform variance (see the notes)
    b = r_imu.standard_normal() * sc.bias_turn_on / math.sqrt(3.0) + simulate_gauss_markov(
        t, sc.bias_sigma, sc.bias_tau_s, r_imu
    )
    s = r_imu.standard_normal() * sc.scale_turn_on / math.sqrt(3.0) + simulate_gauss_markov(
        t, sc.scale_sigma, sc.scale_tau_s, r_imu
    )
    sigma_acc = sc.acc_noise_density * math.sqrt(sc.imu_rate_hz)
    acc_x = (1.0 + s) * a + b + sigma_acc * r_imu.standard_normal(n)
    gnss_t = np.arange(sc.gnss_offset_s, sc.duration_s, 1.0 / sc.gnss_rate_hz)
    gnss_t = gnss_t[(gnss_t > t[0]) & (gnss_t <= t[-1])]
    k = np.searchsorted(t, gnss_t, side="left") - 1  # t[k] < t_g <= t[k + 1]
    tau = gnss_t - t[k]
    g_d = d[k] + v[k] * tau + 0.5 * a[k] * tau * tau
    err = gnss_errors(sc, gnss_t, r_gnss)
    truth = {"t": t, "d": d, "v": v, "a": a, "b": b, "S": s}
    return SimulatedDrive(t, acc_x, gnss_t, g_d + err, g_d, truth, sc, seed)


def pcrlb(
    cfg: PfnavConfig,
    runs: int,
    gnss_keep=None,
    seed0: int = 1,
    smoothing: bool = False,
    process: str = "scenario",
) -> dict[str, np.ndarray]:
    """The bound over time of the reference process on the sensors of ``cfg.simulation``
    (see the module notes: what it bounds), the accelerometer's information averaged over
    ``runs`` trajectories (seeds ``seed0``…).

    Parameters
    ----------
    cfg : PfnavConfig
        The scenario's configuration (``simulation``: the sensors; ``model``: the reference
        motion's jerk density and prior).
    runs : int
        Trajectories in the Monte Carlo expectation.
    gnss_keep : callable, optional
        ``gnss_keep(gnss_t) -> bool mask`` of the fixes the filters get (an outage's cut).
    seed0 : int
        The first trajectory's seed.
    smoothing : bool
        Also the bound on estimates that use the data after each instant too (a smoother's):
        ``pcrlb_smoothed_position_m``, ``pcrlb_smoothed_velocity_mps``.
    process : {"scenario", "reference"}
        Whose trajectories the accelerometer's information is averaged over: the scenario
        simulator's (a yardstick on its data, not a floor), or the reference process's
        (:func:`simulate_reference`: its PCRLB, a floor on its data).

    Returns
    -------
    dict with ``t`` (s), ``pcrlb_position_m`` and ``pcrlb_velocity_mps`` (√ of the bound).
    """
    if process not in ("scenario", "reference"):
        raise ValueError(f"process must be 'scenario' or 'reference', not {process!r}")
    sc = cfg.simulation
    md = cfg.model
    if process == "scenario":
        sims = [simulate(sc, seed0 + r) for r in range(runs)]
    else:
        sims = [simulate_reference(cfg, seed0 + r) for r in range(runs)]
    t = sims[0].imu_t
    dt = np.diff(t, prepend=t[0])
    # the simulator's own accelerometer noise, per sample at its rate
    r_acc = max(sc.acc_noise_density, 1e-9) ** 2 * sc.imu_rate_hz
    # E[Hᵀ R⁻¹ H] over trajectories, H = [0, 0, 1 + s, 1, 1, a, a, 0]
    acc_info = np.zeros((t.size, N_BOUND, N_BOUND))
    for sim in sims:
        h = np.zeros((t.size, N_BOUND))
        h[:, 2] = 1.0 + sim.truth["S"]
        h[:, 3] = 1.0
        h[:, 4] = 1.0
        h[:, 5] = sim.truth["a"]
        h[:, 6] = sim.truth["a"]
        acc_info += np.einsum("ki,kj->kij", h, h) / r_acc
    acc_info /= runs

    gnss_t = sims[0].gnss_t
    if gnss_keep is not None:
        gnss_t = gnss_t[gnss_keep(gnss_t)]
    gnss_t = gnss_t[(gnss_t >= t[0]) & (gnss_t <= t[-1])]
    step = np.searchsorted(t, gnss_t, side="left")
    t_prev = np.concatenate([[t[0]], t[:-1]])
    fix_tau = gnss_t - t_prev[step]
    fix_dt = np.diff(gnss_t, prepend=gnss_t[0] if gnss_t.size else 0.0)
    steps = np.arange(t.size)
    fix_lo = np.searchsorted(step, steps, side="left").astype(np.int64)
    fix_hi = np.searchsorted(step, steps, side="right").astype(np.int64)

    p0 = np.diag(
        [
            md.prior_d_sigma**2,
            md.prior_v_sigma**2,
            md.prior_a_sigma**2,
            sc.bias_turn_on**2 / 3.0,
            sc.bias_sigma**2,
            sc.scale_turn_on**2 / 3.0,
            sc.scale_sigma**2,
            sc.gnss_gm_sigma_m**2,
        ]
    )
    # a direction of zero prior variance would make the information form singular
    p0 += np.eye(N_BOUND) * 1e-12
    info = mixture_information(
        max(sc.gnss_white_sigma_m, 1e-3), sc.gnss_outlier_prob, sc.gnss_outlier_sigma_m
    )
    out = np.empty((t.size, 2))
    cap = t.size + gnss_t.size if smoothing else 0
    rec = (
        np.empty((cap, N_BOUND, N_BOUND)),
        np.empty((cap, N_BOUND, N_BOUND)),
        np.empty((cap, N_BOUND, N_BOUND)),
        np.empty(cap, np.int64),
        np.zeros(1, np.int64),
    )
    p_end = p0.copy()
    _bound_recursion(
        p0,
        dt,
        acc_info,
        fix_lo,
        fix_hi,
        fix_tau,
        fix_dt,
        info,
        md.jerk_noise_density**2,
        sc.bias_sigma,
        sc.bias_tau_s,
        sc.scale_sigma,
        sc.scale_tau_s,
        sc.gnss_gm_sigma_m,
        sc.gnss_gm_tau_s,
        out,
        *rec,
        p_end,
    )
    res = {
        "t": t,
        "pcrlb_position_m": np.sqrt(out[:, 0]),
        "pcrlb_velocity_mps": np.sqrt(out[:, 1]),
    }
    if smoothing:
        m = int(rec[4][0])
        rec_p, rec_f, rec_q, rec_step = (r[:m] for r in rec[:4])
        sm = np.empty((m, 2))
        _smoothing_backward(rec_p, rec_f, rec_q, p_end, sm)
        # sample k is the state before the first motion after it; after the last, the end
        motion = np.nonzero(rec_f[:, 0, 1] != 0.0)[0]
        pos = np.searchsorted(rec_step[motion], np.arange(t.size), side="right")
        var = np.tile(out[-1], (t.size, 1))
        has = pos < motion.size
        var[has] = sm[motion[pos[has]]]
        res["pcrlb_smoothed_position_m"] = np.sqrt(var[:, 0])
        res["pcrlb_smoothed_velocity_mps"] = np.sqrt(var[:, 1])
    return res
