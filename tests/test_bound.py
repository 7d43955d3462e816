"""The PCRLB is the floor it says it is: on the data of its own reference process
(:func:`pfnav.evaluate.bound.simulate_reference`) it is the exact Kalman covariance where the
model is linear, and no filter or smoother beats it beyond Monte Carlo noise.

The Monte Carlo tests are one-sided: a run's error is dominated by the GNSS Gauss–Markov error
(2 m over 30 s), so each run's time-mean of e²/bound is a heavy-tailed variable with a few
independent samples in it; over R runs its mean has a standard error ``se`` measured from the
runs themselves, and the test fails only when the mean lies more than 3 se under 1 (a false
alarm about once in 740 for a true floor, by the central limit theorem over R = 200 runs). The
full check — 200 runs of every filter and smoother on the paper scenario's sensors and
duration — is ``python benchmarks/bound_floor.py`` (minutes); here the same with a 20 s drive
at a 10 Hz IMU, the EKF and its RTS smoother on 200 runs, the PF and its smoother on 30.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.config import load_config
from pfnav.evaluate.bound import pcrlb, simulate_reference
from pfnav.evaluate.outages import Outage, apply_outages
from pfnav.pipeline.run import fuse

DUR = 20.0
OUTAGE = Outage(8.0, 4.0)
# the scenario's sensors on a short drive at 10 Hz, and filters that know the reference
# process's prior means (0: the process draws d, v, a about 0) — else their prior is centred on
# the first fix, which costs them the prior's information and makes the test weaker
BASE = {
    "simulation.duration_s": DUR,
    "simulation.imu_rate_hz": 10.0,
    "model.prior_d_mean": 0.0,
    "model.prior_v_mean": 0.0,
}


def _keep(gt):
    return apply_outages(gt, [OUTAGE], DUR)


def _exact_kf_variance(cfg, sim) -> np.ndarray:
    """The position variance of the exact Kalman filter of the reference process with the scale
    factor held at 0 (a linear-Gaussian model), written from the process's description (the
    bound module's notes), not from its code: states [d, v, a, b0, b_gm, e]."""
    sc, md = cfg.simulation, cfg.model
    p = np.diag(
        [
            md.prior_d_sigma**2,
            md.prior_v_sigma**2,
            md.prior_a_sigma**2,
            sc.bias_turn_on**2 / 3.0,
            sc.bias_sigma**2,
            sc.gnss_gm_sigma_m**2,
        ]
    )
    r_acc = sc.acc_noise_density**2 * sc.imu_rate_hz
    h_acc = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 0.0])
    t = sim.imu_t
    out = np.empty(t.size)
    g, t_last = 0, None
    for k in range(t.size):
        while g < sim.gnss_t.size and sim.gnss_t[g] <= t[k]:
            if t_last is not None:
                be = math.exp(-(sim.gnss_t[g] - t_last) / sc.gnss_gm_tau_s)
                p[5, :] *= be
                p[:, 5] *= be
                p[5, 5] += sc.gnss_gm_sigma_m**2 * (1 - be * be)
            t_last = sim.gnss_t[g]
            tau = sim.gnss_t[g] - t[k - 1]
            h = np.array([1.0, tau, 0.5 * tau * tau, 0.0, 0.0, 1.0])
            ph = p @ h
            p = p - np.outer(ph, ph) / (h @ ph + sc.gnss_white_sigma_m**2)
            g += 1
        if k > 0:
            dt = t[k] - t[k - 1]
            f = np.eye(6)
            f[0, 1], f[0, 2], f[1, 2] = dt, 0.5 * dt * dt, dt
            f[4, 4] = math.exp(-dt / sc.bias_tau_s)
            p = f @ p @ f.T
            p[2, 2] += md.jerk_noise_density**2 * dt
            p[4, 4] += sc.bias_sigma**2 * (1 - f[4, 4] ** 2)
        ph = p @ h_acc
        p = p - np.outer(ph, ph) / (h_acc @ ph + r_acc)
        out[k] = p[0, 0]
    return out


def test_the_bound_is_the_exact_kalman_covariance_where_the_model_is_linear():
    """With no scale factor the reference process is linear and Gaussian, and its PCRLB is the
    Kalman filter's covariance exactly, on every trajectory: the recursion, the fix timing
    (τ after the sample before), the GNSS error's moves and the first accelerometer sample."""
    cfg = load_config(
        None, {**BASE, "simulation.scale_turn_on": 0.0, "simulation.scale_sigma": 0.0}
    )
    b = pcrlb(cfg, 3, process="reference")
    var = _exact_kf_variance(cfg, simulate_reference(cfg, 1))
    np.testing.assert_allclose(b["pcrlb_position_m"] ** 2, var, rtol=1e-6)


def _ratios(cfg, runs: int, bound: dict, seed0: int = 1) -> dict[str, tuple[float, float]]:
    """Per estimator (forward, smoothed): the mean over runs of the time-mean of e²/bound and
    its standard error."""
    per = {"forward": [], "smoothed": []}
    for seed in range(seed0, seed0 + runs):
        sim = simulate_reference(cfg, seed)
        run = fuse(
            cfg, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d, outages=[OUTAGE],
            truth=sim.truth, smooth=True,
        )  # fmt: skip
        d = np.interp(run.result.t, sim.truth["t"], sim.truth["d"])
        t = run.result.t
        for name, mean, key in (
            ("forward", run.result.mean[:, 0], "pcrlb_position_m"),
            ("smoothed", run.smoothed.mean[:, 0], "pcrlb_smoothed_position_m"),
        ):
            b2 = np.interp(t, bound["t"], bound[key]) ** 2
            per[name].append(float(np.mean((mean - d) ** 2 / b2)))
    return {
        k: (float(np.mean(v)), float(np.std(v, ddof=1) / math.sqrt(runs))) for k, v in per.items()
    }


@pytest.mark.parametrize(
    ("method", "runs"), [("ekf", 200), ("pf", 30)], ids=["ekf-rts-200", "pf-smoother-30"]
)
def test_no_filter_or_smoother_beats_the_bound_on_its_process(method, runs):
    cfg = load_config(None, {**BASE, "filter.method": method, "filter.particles": 100})
    # the bound's expectation over trajectories on other seeds than the runs'
    bound = pcrlb(cfg, 200, _keep, seed0=10_001, smoothing=True, process="reference")
    for name, (ratio, se) in _ratios(cfg, runs, bound).items():
        assert ratio > 1.0 - 3.0 * se, (method, name, ratio, se)
        # and the EKF, whose model is the process's but for its bias and scale-factor priors
        # and a little velocity noise, is close to efficient (measured: see the benchmark)
        assert ratio < 1.6, (method, name, ratio, se)


def test_a_bound_for_more_process_noise_than_the_data_have_is_beaten():
    """The direction the bound's notes state: extra process noise raises a bound. The same EKF
    runs beat a bound computed for a GNSS error that wanders twice as far as the data's (the
    process noise that dominates a position bound here; the acceleration's jerk density hardly
    enters, since the accelerometer reads a to 6 mm/s² at every sample) — so the floor test
    above can fail when the bound's process is not the data's."""
    cfg = load_config(None, {**BASE, "filter.method": "ekf"})
    loud = load_config(None, {**BASE, "simulation.gnss_gm_sigma_m": 4.0})
    bound = pcrlb(loud, 50, _keep, seed0=10_001, smoothing=True, process="reference")
    for name, (ratio, se) in _ratios(cfg, 40, bound).items():
        assert ratio + 3.0 * se < 1.0, (name, ratio, se)
