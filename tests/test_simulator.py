"""The simulator: truth self-consistent, sensor noise as configured, runs reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.config import SimulationConfig
from pfnav.sensors.gauss_markov import simulate_gauss_markov
from pfnav.sim.drive1d import simulate


def test_drive_shape_and_kinematics():
    sim = simulate(seed=4)
    tr = sim.truth
    cfg = sim.config
    assert tr["v"][0] == 0.0 and abs(tr["v"][-1]) < 1e-9  # standing start, stop at the end
    assert 0.75 * cfg.max_speed_mps < tr["v"].max() <= cfg.max_speed_mps + 1e-9
    assert tr["v"].min() > -1e-9
    # closed-form d, v, a agree with each other (trapezoid integration at 100 Hz)
    t = tr["t"]
    v_int = np.concatenate([[0.0], np.cumsum(0.5 * (tr["a"][1:] + tr["a"][:-1]) * np.diff(t))])
    d_int = np.concatenate([[0.0], np.cumsum(0.5 * (tr["v"][1:] + tr["v"][:-1]) * np.diff(t))])
    assert np.max(np.abs(v_int - tr["v"])) < 1e-3
    assert np.max(np.abs(d_int - tr["d"])) < 1e-2
    # smooth in jerk: no step in acceleration larger than a few mm/s² per sample
    assert np.max(np.abs(np.diff(tr["a"]))) < 0.01
    # GNSS epochs on their own clock, between IMU samples
    frac = (sim.gnss_t * cfg.imu_rate_hz) % 1.0
    assert np.all((frac > 1e-6) & (frac < 1 - 1e-6))


def test_accelerometer_and_gnss_noise_match_configuration():
    cfg = SimulationConfig()
    acc_res, gnss_err, b0, s0 = [], [], [], []
    for seed in range(1, 21):
        sim = simulate(cfg, seed)
        tr = sim.truth
        acc_res.append(sim.acc_x - ((1 + tr["S"]) * tr["a"] + tr["b"]))
        gnss_err.append(sim.gnss_d - sim.gnss_truth_d)
        b0.append(tr["b"][0])
        s0.append(tr["S"][0])
    sig_acc = cfg.acc_noise_density * np.sqrt(cfg.imu_rate_hz)
    assert np.std(np.concatenate(acc_res)) == pytest.approx(sig_acc, rel=0.02)
    sig_gnss = np.hypot(cfg.gnss_gm_sigma_m, cfg.gnss_white_sigma_m)
    # 20 drives of 150 s hold ~100 correlation times of the GM error: ±25 % is ~3 σ
    assert np.std(np.concatenate(gnss_err)) == pytest.approx(sig_gnss, rel=0.25)
    # turn-on values inside their intervals (plus a few σ of the Gauss–Markov part)
    assert np.max(np.abs(b0)) < cfg.bias_turn_on + 4 * cfg.bias_sigma
    assert np.max(np.abs(s0)) < cfg.scale_turn_on + 4 * cfg.scale_sigma


def test_gauss_markov_statistics():
    rng = np.random.default_rng(3)
    t = np.arange(200_000) * 0.1
    x = simulate_gauss_markov(t, 2.0, 5.0, rng)
    assert np.std(x) == pytest.approx(2.0, rel=0.05)
    lag = 10  # 1 s
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1.0 / 5.0), abs=0.02)


def test_simulation_is_reproducible():
    a, b, c = simulate(seed=9), simulate(seed=9), simulate(seed=10)
    assert np.array_equal(a.acc_x, b.acc_x) and np.array_equal(a.gnss_d, b.gnss_d)
    assert not np.array_equal(a.acc_x, c.acc_x)
