"""EKF, UKF and the RBPF (whatever its particle count) equal the exact Kalman filter when S is
held at 0, where the model is linear-Gaussian; and on the full model they stay consistent."""

from __future__ import annotations

import numpy as np
import pytest
from kalman_reference import linear_model, reference_kf

from pfnav.config import ModelConfig, SimulationConfig
from pfnav.filters.kalman import KalmanFilter, project_scale
from pfnav.filters.particle import ParticleFilterSettings, run_filter
from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
from pfnav.models.along_track import AlongTrackModel
from pfnav.sim.drive1d import simulate


@pytest.fixture(scope="module")
def linear_case():
    sim = simulate(SimulationConfig(duration_s=25.0, scale_turn_on=0.0, scale_sigma=0.0), 7)
    keep = ~((sim.gnss_t > 14.0) & (sim.gnss_t < 19.0))
    gt, gd = sim.gnss_t[keep], sim.gnss_d[keep]
    kf_mean, kf_var = reference_kf(sim.imu_t, sim.acc_x, gt, gd)
    return sim, gt, gd, kf_mean, kf_var


def _filters():
    m = linear_model()
    yield "ekf", KalmanFilter(m, "ekf")
    yield "ukf", KalmanFilter(m, "ukf")
    for n in (1, 7):
        yield (
            f"rbpf{n}",
            RaoBlackwellisedParticleFilter(m, ParticleFilterSettings(particles=n, seed=3)),
        )


@pytest.mark.parametrize(
    "name, filt", list(_filters()), ids=lambda v: v if isinstance(v, str) else ""
)
def test_equals_exact_kalman_filter_with_s_held_at_zero(linear_case, name, filt):
    sim, gt, gd, kf_mean, kf_var = linear_case
    res = run_filter(filt, sim.imu_t, sim.acc_x, gt, gd)
    sd = np.sqrt(kf_var)
    np.testing.assert_allclose(res.mean[:, :4], kf_mean, atol=1e-6 * sd.max(), rtol=1e-6)
    np.testing.assert_allclose(res.std[:, :4] ** 2, kf_var, rtol=1e-5, atol=1e-12)
    assert np.all(np.abs(res.mean[:, 4]) < 1e-12)  # S stays at 0


def test_ukf_and_ekf_agree_closely_on_the_mild_nonlinearity():
    """With ±3 % scale factor the product S·a is mildly nonlinear: the unscented and the
    linearised update differ, but by far less than their own uncertainty."""
    sim = simulate(seed=5)
    m = AlongTrackModel.from_config(ModelConfig())
    e = run_filter(KalmanFilter(m, "ekf"), sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d)
    u = run_filter(KalmanFilter(m, "ukf"), sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d)
    assert np.max(np.abs(e.mean[:, 0] - u.mean[:, 0]) / e.std[:, 0]) < 0.2
    assert not np.array_equal(e.mean, u.mean)


def test_kalman_filters_and_rbpf_cover_the_truth():
    sim = simulate(seed=2)
    m = AlongTrackModel.from_config(ModelConfig())
    keep = ~((sim.gnss_t > 60.0) & (sim.gnss_t < 80.0))
    gt, gd = sim.gnss_t[keep], sim.gnss_d[keep]
    for filt in (
        KalmanFilter(m, "ekf"),
        KalmanFilter(m, "ukf"),
        RaoBlackwellisedParticleFilter(m, ParticleFilterSettings(particles=30, seed=1)),
    ):
        res = run_filter(filt, sim.imu_t, sim.acc_x, gt, gd)
        err = res.mean[:, 0] - sim.truth["d"]
        assert np.mean(np.abs(err) <= 2 * res.std[:, 0]) > 0.9
        assert np.sqrt(np.mean(err**2)) < 4.0


def test_scale_projection_is_the_conditional_mean_on_the_bound():
    """Outside its support S goes to the bound and every other state to its Gaussian
    conditional mean given S there (the independent reference: the textbook formula for a
    partitioned Gaussian); inside, nothing moves."""
    rng = np.random.default_rng(3)
    m = rng.standard_normal((6, 6))
    p = m @ m.T + 0.1 * np.eye(6)
    x = rng.standard_normal(6)
    lo, hi = x[4] - 0.5, x[4] - 0.1  # S above its interval
    others = [0, 1, 2, 3, 5]
    expect = x[others] + p[others, 4] / p[4, 4] * (hi - x[4])
    y = x.copy()
    project_scale(y, p.copy(), lo, hi)
    assert y[4] == hi
    np.testing.assert_allclose(y[others], expect, rtol=1e-12)
    z = x.copy()
    project_scale(z, p, x[4] - 1.0, x[4] + 1.0)
    np.testing.assert_array_equal(z, x)


def test_ukf_factorisation_counts_a_matrix_that_is_not_psd():
    # a state held fixed (zero variance) is a zero column, silently; a negative pivot (P not
    # positive semi-definite) is a zero column too, but counted for the run to report
    from pfnav.filters.kalman import chol_psd

    rng = np.random.default_rng(2)
    a = rng.normal(size=(5, 5))
    p = a @ a.T
    p[4, :] = p[:, 4] = 0.0  # held fixed
    flags = np.zeros(1, np.int64)
    low = chol_psd(p, flags)
    np.testing.assert_allclose(low @ low.T, p, atol=1e-10)
    assert flags[0] == 0
    p[2, 2] = -1.0
    chol_psd(p, flags)
    assert flags[0] >= 1
