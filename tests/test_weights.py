"""Log-domain weights: huge negative log-likelihoods are fine; a dead cloud fails loudly."""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.config import ModelConfig
from pfnav.filters.particle import (
    FilterDegeneracyError,
    ParticleFilterSettings,
    normalise_log_weights,
    run_particle_filter,
)
from pfnav.models.along_track import AlongTrackModel


def test_normalise_survives_loglik_around_minus_1e4():
    rng = np.random.default_rng(0)
    logw = -1e4 + rng.normal(0, 3, 500)
    ref = np.exp(logw - logw.max())
    ref /= ref.sum()
    lse, ess = normalise_log_weights(logw)
    w = np.exp(logw)
    assert np.isfinite(lse) and np.all(np.isfinite(w))
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(w, ref, rtol=1e-9)
    assert ess == pytest.approx(1.0 / np.sum(ref**2), rel=1e-9)


def test_normalise_reports_a_dead_cloud():
    logw = np.full(10, -np.inf)
    lse, ess = normalise_log_weights(logw)
    assert np.isnan(lse) and ess == 0.0
    logw = np.full(10, np.nan)
    assert np.isnan(normalise_log_weights(logw)[0])


def test_far_outlier_fix_is_survived(short_drive):
    """A fix 2 km off gives log-likelihoods of about -1e6: the cloud collapses onto its best
    particle but the weights stay finite and the filter goes on. With the gross-fix rule on
    (the default) such a fix is rejected before it is weighed (tests/test_gross_fixes.py), so
    the log-domain weights are tested with the rule off (monitor_fixes = 0)."""
    sim = short_drive
    gd = sim.gnss_d.copy()
    gd[40] += 2000.0
    res = run_particle_filter(
        AlongTrackModel.from_config(ModelConfig()),
        ParticleFilterSettings(particles=200, seed=1, monitor_fixes=0),
        sim.imu_t,
        sim.acc_x,
        sim.gnss_t,
        gd,
    )
    assert np.all(np.isfinite(res.mean)) and np.all(np.isfinite(res.std))
    clean = run_particle_filter(
        AlongTrackModel.from_config(ModelConfig()),
        ParticleFilterSettings(particles=200, seed=1, monitor_fixes=0),
        sim.imu_t,
        sim.acc_x,
        sim.gnss_t,
        sim.gnss_d,
    )
    # a Gaussian likelihood (no outlier mixture, no gross-fix rule, no monitor) is pulled
    # hundreds of metres by the fix; the fixes after it bring it back: by the end of the drive
    # within 2.5 m of where the same filter on the clean fixes is (measured 3.7 m against
    # 1.4 m: the collapsed cloud regrows its spread only through the process noise, its bias
    # and scale-factor columns pulled too)
    err = np.abs(np.interp(sim.gnss_t, res.t, res.mean[:, 0]) - sim.gnss_truth_d)
    err0 = np.abs(np.interp(sim.gnss_t, clean.t, clean.mean[:, 0]) - sim.gnss_truth_d)
    assert err[40] > 10.0
    assert err[-10:].max() < err0[-10:].max() + 2.5, (err[-10:], err0[-10:])


def test_nan_measurement_fails_loudly(short_drive):
    sim = short_drive
    acc = sim.acc_x.copy()
    acc[500] = np.nan
    with pytest.raises(FilterDegeneracyError, match="t = 5.000 s"):
        run_particle_filter(
            AlongTrackModel.from_config(ModelConfig()),
            ParticleFilterSettings(particles=50),
            sim.imu_t,
            acc,
            sim.gnss_t,
            sim.gnss_d,
        )
