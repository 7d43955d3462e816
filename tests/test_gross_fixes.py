"""Gross fixes in the along-track model: a fix far off the filter's prediction is rejected and
counted, never pulls the cloud or re-seeds it onto itself; a run of rejected fixes that agree
among themselves (the cloud is lost, not the fixes wrong) releases the lockout, one that does
not (outliers) keeps it."""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.config import load_config
from pfnav.models.along_track import GROSS_CONFIRM
from pfnav.pipeline.run import fuse
from pfnav.sim.drive1d import simulate

OUTLIERS = {300: 10_000.0, 100: 100.0, 250: -100.0, 420: 100.0}  # fix index: error [m]


def _fuse(gnss_d: np.ndarray, sim, truth=None, **over):
    cfg = load_config(None, {"filter.seed": 0, **over})
    return fuse(cfg, sim.imu_t, sim.acc_x, sim.gnss_t, gnss_d, truth=truth or sim.truth)


def _run(gnss_d: np.ndarray, sim, truth=None, **over) -> dict:
    return _fuse(gnss_d, sim, truth, **over).summary


@pytest.fixture(scope="module")
def sim():
    return simulate(load_config(None, {}).simulation, 1)


@pytest.mark.parametrize("prob", [0.0, 0.05], ids=["gaussian", "mixture"])
def test_gross_outliers_are_rejected_counted_and_move_nothing(sim, prob):
    over = {"model.gnss_outlier_prob": prob}
    clean = _run(sim.gnss_d, sim, **over)
    d = sim.gnss_d.copy()
    for i, e in OUTLIERS.items():
        d[i] += e
    got = _run(d, sim, **over)
    # one 10 km outlier swung the default PF to -855 m (RMSE 727 m); now: the clean log's
    # RMSE (measured 2.608 against 2.614 m, seed 1) and each outlier counted
    assert got["rmse_position_m"] < 1.02 * clean["rmse_position_m"] + 0.05, (got, clean)
    assert got["gnss_rejected"] - clean["gnss_rejected"] == len(OUTLIERS), got["gnss_rejected"]
    assert got["reseeds"] == clean["reseeds"] and got["gnss_outlier_releases"] == 0
    if prob == 0.0:
        assert clean["gnss_rejected"] == 0  # a consistent filter rejects nothing


def _shifted_truth(sim, t_jump: float, jump: float) -> dict:
    tr = dict(sim.truth)
    tr["d"] = tr["d"] + np.where(tr["t"] >= t_jump, jump, 0.0)
    return tr


@pytest.mark.parametrize("prob", [0.0, 0.05], ids=["gaussian", "mixture"])
def test_a_consistent_run_of_rejected_fixes_releases_the_lockout(sim, prob):
    # every fix from 80 s on lies 60 m further along (the track the fixes describe jumps, as
    # when the cloud is lost): the first are rejected, then the run agrees with itself and
    # the lockout is released onto it, once
    t_jump, jump = 80.0, 60.0
    d = sim.gnss_d + np.where(sim.gnss_t >= t_jump, jump, 0.0)
    truth = _shifted_truth(sim, t_jump, jump)
    run = _fuse(d, sim, truth, **{"model.gnss_outlier_prob": prob})
    got = run.summary
    # a run of GROSS_CONFIRM gross fixes (Gaussian), of gnss_gate_release + 1 read as
    # outliers (mixture), the last of them taken
    run_len = GROSS_CONFIRM if prob == 0 else load_config(None, {}).filter.gnss_gate_release + 1
    assert got["gnss_outlier_releases"] == 1, got
    assert got["gnss_rejected"] == run_len, got["gnss_rejected"]
    # scored against the track the fixes describe, from 5 s after the jump (the run takes
    # at most 2.25 s at 4 Hz): as close to it as the clean run is to the truth (2.61 m)
    clean = _run(sim.gnss_d, sim, **{"model.gnss_outlier_prob": prob})
    t, d_est = run.result.t, run.result.mean[:, 0]
    after = t >= t_jump + 5.0
    err = d_est[after] - np.interp(t[after], truth["t"], truth["d"])
    assert np.sqrt(np.mean(err**2)) < 1.5 * clean["rmse_position_m"] + 0.5, err


def test_outliers_that_disagree_keep_the_lockout(sim):
    # twelve fixes in a row, each off by its own hundreds of metres: a run of rejected fixes
    # that is no track; none is taken, nothing re-seeds, the run is the clean one's
    rng = np.random.default_rng(3)
    d = sim.gnss_d.copy()
    burst = np.arange(200, 212)
    d[burst] += rng.choice([-1.0, 1.0], burst.size) * rng.uniform(100.0, 1000.0, burst.size)
    clean = _run(sim.gnss_d, sim)
    got = _run(d, sim)
    assert got["gnss_outlier_releases"] == 0 and got["gnss_rejected"] == burst.size, got
    assert got["rmse_position_m"] < 1.05 * clean["rmse_position_m"] + 0.1, (got, clean)
