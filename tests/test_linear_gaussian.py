"""With S held at 0 and Gaussian priors and noise the model is linear-Gaussian: the particle
filter's posterior mean and variance must converge to an exact Kalman filter's as N grows.

The reference is the exact Kalman filter of ``kalman_reference.py``, written from the
model's documented equations.
"""

from __future__ import annotations

import numpy as np
import pytest
from kalman_reference import linear_model, reference_kf

from pfnav.config import SimulationConfig
from pfnav.filters.particle import ParticleFilterSettings, run_particle_filter
from pfnav.sim.drive1d import simulate


@pytest.fixture(scope="module")
def case():
    sim = simulate(SimulationConfig(duration_s=25.0, scale_turn_on=0.0, scale_sigma=0.0), 7)
    # cut an outage so the comparison also covers dead reckoning
    keep = ~((sim.gnss_t > 14.0) & (sim.gnss_t < 19.0))
    gt, gd = sim.gnss_t[keep], sim.gnss_d[keep]
    kf_mean, kf_var = reference_kf(sim.imu_t, sim.acc_x, gt, gd)
    return sim, gt, gd, kf_mean, kf_var


def pf_error(case, n, draws, seed=11, position="marginalised"):
    sim, gt, gd, kf_mean, kf_var = case
    settings = ParticleFilterSettings(
        particles=n, roughening=0.0, acceleration_draws=draws, seed=seed, position=position
    )
    res = run_particle_filter(linear_model(), settings, sim.imu_t, sim.acc_x, gt, gd)
    idx = np.searchsorted(sim.imu_t, [3.0, 8.0, 14.0, 18.9, 24.0])
    sd = np.sqrt(kf_var[idx])
    mean_err = np.abs(res.mean[idx, :4] - kf_mean[idx]) / sd  # in KF standard deviations
    var_ratio = res.std[idx, :4] ** 2 / kf_var[idx]
    return mean_err, var_ratio


@pytest.mark.parametrize("position", ["marginalised", "sampled"])
def test_independent_draws_converge_to_the_kalman_filter(case, position):
    # marginalised: position and velocity as Kalman means per particle (the default);
    # sampled: all five states drawn, as in the paper
    coarse, _ = pf_error(case, 1000, "independent", position=position)
    fine, ratio = pf_error(case, 100_000, "independent", position=position)
    # measured over seeds: ~0.2-0.4 σ at N = 1000, 0.04 σ at N = 100 000 (Monte Carlo error
    # that resampling accumulates shrinks as 1/sqrt(N)); 0.1 σ and 10 % in variance leave room
    # for that noise but not for a bias in the filter
    assert fine.max() < 0.1, fine
    assert np.all(np.abs(ratio - 1.0) < 0.1), ratio
    assert fine.mean() < coarse.mean()


def test_common_draws_converge_except_for_the_acceleration_draw(case):
    fine, ratio = pf_error(case, 20_000, "common")
    dvb = [0, 1, 3]
    # the shared draw moves the whole cloud by a velocity random walk of ~0.0014 m/s/√s,
    # a few hundredths of a posterior σ here (measured: <= 0.04 σ, variance within 3 %)
    assert fine[:, dvb].max() < 0.1, fine
    assert np.all(np.abs(ratio[:, dvb] - 1.0) < 0.1), ratio
    # the acceleration's spread lacks the draw's share: it can only be smaller than exact
    assert np.all(ratio[:, 2] <= 1.05)
