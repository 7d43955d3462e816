"""The position a sensor log's 1-D solution is scored and mapped by: the distance along the
fixes' track, d + e, when the fixes' distance is integrated from their speeds (a random-walk
error e the track shares), with the σ of the sum, not of d alone."""

import numpy as np
import pytest

from pfnav.config import PfnavConfig
from pfnav.evaluate.metrics import truth_at
from pfnav.pipeline.filtering import filter_along_track
from pfnav.pipeline.score import score_along_track
from pfnav.pipeline.start_along_track import truth_shares_fixes
from pfnav.sim.drive1d import simulate

RW = 0.02  # m/√s: a 5 cm/s speed error at 6 Hz integrated (the real logs' 0.02)


def _run(seed: int, method: str, shared: bool = True):
    """A simulated drive whose fixes are a white 1 cm position on a distance that carries the
    integrated speeds' random walk e (as a sensor log's along-track distance does), fused with
    the model told both; the truth on the track is d + e (``shared``: a truth that is the
    fixes), else the path's own d (an independent reference)."""
    cfg = PfnavConfig()
    sim_cfg = cfg.simulation.model_copy(
        update={"duration_s": 300.0, "gnss_gm_sigma_m": 0.0, "gnss_white_sigma_m": 0.01}
    )
    sim = simulate(sim_cfg, seed)
    rng = np.random.default_rng(100 + seed)
    dt = np.diff(sim.gnss_t, prepend=sim.gnss_t[0])
    e = np.cumsum(RW * np.sqrt(dt) * rng.standard_normal(sim.gnss_t.size))
    model = cfg.model.model_copy(
        update={"gnss_sigma_m": 0.01, "gnss_gm_sigma_m": 0.01, "gnss_rw_density": RW}
    )
    # 50 particles: the RBPF samples only S, and at 50 its coverage (0.946-0.960 on seeds
    # 0-2) and NEES (0.97) sit as well inside the bars as at 200
    flt = cfg.filter.model_copy(update={"method": method, "particles": 50, "seed": seed})
    cfg = cfg.model_copy(update={"model": model, "filter": flt})
    run = filter_along_track(
        cfg, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d + e, None, [], {}, smooth=False
    )
    run.on_track, run.truth_on_track, run.track_rw_density = True, shared, RW
    d_on_track = sim.truth["d"] + (np.interp(sim.imu_t, sim.gnss_t, e) if shared else 0.0)
    score_along_track(run, {"t": sim.imu_t, "d": d_on_track})
    return run, d_on_track


@pytest.mark.parametrize("method", ["ekf", "rbpf"])
def test_track_sigma_covers_the_track_position(method):
    # 3 seeds × 300 s: the 95 % coverage of the distance along the track, and the NEES of
    # its σ near 1 (its spread over ~7 independent 40 s stretches a seed: a ±0.5 band);
    # d's own σ, the sum's parts each wandering, would claim far less than is known
    nees, cov_d = [], []
    for seed in range(3):
        run, truth = _run(seed, method)
        res = run.result
        assert res.track_mean.shape == res.t.shape
        err = res.track_mean - truth_at(res.t, run.truth["t"], run.truth["d"])
        nees.append(np.mean((err / res.track_std) ** 2))
        cov_d.append(np.mean(np.abs(err) <= 1.96 * res.std[:, 0]))
        assert run.summary["coverage_95_position"] == pytest.approx(0.95, abs=0.05)
        # the σ of d alone is several times the sum's (Cov(d, e) < 0: the fixes pin d + e)
        assert np.median(res.std[:, 0]) > 3.0 * np.median(res.track_std)
    assert 0.5 < np.mean(nees) < 1.5
    assert min(cov_d) > 0.995


def test_track_sigma_covers_an_independent_truth():
    # an independent reference does not share the fixes' integration error: the track's
    # σ alone would claim the random walk known (a consumer car's 1-D coverage 0.23-0.96,
    # mean 0.59, on the simulated grades); with its variance q²(t - t0) added the pooled
    # coverage over 12 seeds × 300 s is near 0.95 (a walk's coverage by seed is either
    # near 1 or well below it, so the pool, not each seed: 12 seeds' pooled share has a
    # spread of about ±0.03) and the NEES near 1
    inside, nees = [], []
    for seed in range(12):
        run, truth = _run(seed, "ekf", shared=False)
        res = run.result
        pos, sd = run.position()
        err = pos - truth_at(res.t, run.truth["t"], run.truth["d"])
        after = res.t > run.gnss_t[0] + 10.0
        inside.append(np.abs(err[after]) <= 1.96 * sd[after])
        nees.append(np.mean((err[after] / sd[after]) ** 2))
        # what the filter's track σ alone would claim
        assert np.median(res.track_std) < 0.5 * np.median(sd[after])
    assert 0.9 <= np.mean(np.concatenate(inside)) <= 0.99
    assert 0.5 < np.mean(nees) < 1.6


def test_truth_that_is_the_fixes_is_told_from_an_independent_one():
    # the scorer's choice: a truth that is the fixes (to 1 mm) shares their integration
    # error; an independent path's distance departs from theirs by their random walk
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 300.0, 0.1)
    d = 10.0 * t
    e = np.cumsum(RW * np.sqrt(0.1) * rng.standard_normal(t.size))
    e -= e[0]
    fixes = d + e
    same = {"t": t, "d": fixes + 1e-3 * rng.standard_normal(t.size)}
    assert truth_shares_fixes(t, fixes, same, RW)
    assert not truth_shares_fixes(t, fixes, {"t": t, "d": d}, RW)
    # without a walk's density, the centimetre alone decides
    assert truth_shares_fixes(t, fixes, same, None)
    assert not truth_shares_fixes(t, fixes, {"t": t, "d": d}, None)
