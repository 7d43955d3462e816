"""Batch and online agree exactly; runs are reproducible; drift stays bounded."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import extrapolation_drift

from pfnav.config import ModelConfig, PfnavConfig
from pfnav.evaluate.outages import Outage
from pfnav.filters.particle import ParticleFilter, ParticleFilterSettings, run_particle_filter
from pfnav.models.along_track import AlongTrackModel
from pfnav.pipeline.run import fuse_simulated
from pfnav.sim.drive1d import simulate


@pytest.mark.parametrize("position", ["marginalised", "sampled"])
def test_batch_and_online_are_identical(short_drive, position):
    sim = short_drive
    model = AlongTrackModel.from_config(ModelConfig())
    # a high ESS threshold so that the comparison goes through resampling and roughening
    settings = ParticleFilterSettings(particles=64, seed=5, position=position, ess_threshold=0.9)
    n = 1500
    batch = run_particle_filter(
        model, settings, sim.imu_t[:n], sim.acc_x[:n], sim.gnss_t, sim.gnss_d
    )
    from pfnav.filters.sequential import initial_guess

    d0, v0 = initial_guess(sim.gnss_t, sim.gnss_d)
    pf = ParticleFilter(model, settings, d0=d0, v0=v0)
    g = 0
    means = np.empty((n, 5))
    for k in range(n):
        while g < sim.gnss_t.size and sim.gnss_t[g] <= sim.imu_t[k]:
            pf.add_gnss(sim.gnss_t[g], sim.gnss_d[g])
            g += 1
        means[k], _, _ = pf.step(sim.imu_t[k], sim.acc_x[k])
    assert np.array_equal(means, batch.mean)
    assert batch.resampled.any()  # the comparison went through resampling and roughening


def test_seeded_runs_repeat_exactly_and_seeds_differ(short_drive):
    sim = short_drive
    model = AlongTrackModel.from_config(ModelConfig())

    def go(seed):
        s = ParticleFilterSettings(particles=100, seed=seed)
        return run_particle_filter(model, s, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d)

    a, b, c = go(1), go(1), go(2)
    assert np.array_equal(a.mean, b.mean) and np.array_equal(a.std, b.std)
    assert not np.array_equal(a.mean, c.mean)


def test_outage_drift_bounded_on_a_few_seeds():
    """Default filter, a 20 s outage at 60 s: every seed ends the outage within 20 m (the
    issue's bound) and far inside the drift of going on at the true speed (22-39 m; the
    filter's: 0.2-3.2 m), and the 2σ band covers the truth most of the time."""
    cfg = PfnavConfig()
    for seed in (1, 2, 3, 4):
        cfg.filter.seed = seed
        s = fuse_simulated(cfg, seed, [Outage(60.0, 20.0)]).summary
        sim = simulate(cfg.simulation, seed)
        base = extrapolation_drift(sim.truth, float(sim.gnss_t[0]) + 60.0, 20.0)
        assert s["outages"][0]["drift_m"] < min(20.0, 0.25 * base), (seed, s["outages"], base)
        assert s["coverage_95_position"] > 0.8, (seed, s["coverage_95_position"])
        # velocity, which GNSS positions only give by differencing metres of wandering error,
        # is known to a few tenths of a m/s through the outage
        assert s["rmse_velocity_mps"] < 0.5, (seed, s["rmse_velocity_mps"])


def test_the_theil_sen_line_is_scipys():
    """:func:`pfnav.filters.sequential.theil_sen` (numpy) against
    ``scipy.stats.theilslopes`` on points with outliers and repeated abscissae."""
    from scipy.stats import theilslopes

    from pfnav.filters.sequential import theil_sen

    rng = np.random.default_rng(3)
    for n in (2, 3, 7, 13, 40):
        x = np.round(rng.uniform(0.0, 3.0, n), 1)
        y = 5.0 + 2.0 * x + rng.normal(0.0, 0.3, n)
        y[: n // 4] += 50.0  # outliers
        if np.ptp(x) == 0:
            continue
        slope, icpt, _, _ = theilslopes(y, x)
        got_icpt, got_slope = theil_sen(x, y)
        assert got_slope == pytest.approx(slope, abs=1e-12)
        assert got_icpt == pytest.approx(icpt, abs=1e-12)
