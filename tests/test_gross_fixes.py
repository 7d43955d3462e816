"""Gross fixes in the along-track model: a fix far off the filter's prediction is rejected and
counted, never pulls the cloud or re-seeds it onto itself; a run of rejected fixes that agree
among themselves (the cloud is lost, not the fixes wrong) releases the lockout, one that does
not (outliers) keeps it. One rule (:func:`pfnav.models.along_track.judge_fix`) in every 1-D
filter — PF, RBPF, EKF, UKF — and their smoothers smooth the filter that ran: a rejected fix
is not used there either, and a re-seed is not smoothed across."""

from __future__ import annotations

import numpy as np
import pytest

from pfnav.config import load_config
from pfnav.models.along_track import GROSS_CONFIRM
from pfnav.pipeline.run import fuse
from pfnav.sim.drive1d import simulate

OUTLIERS = {300: 10_000.0, 100: 100.0, 250: -100.0, 420: 100.0}  # fix index: error [m]


# every 1-D filter; the Kalman filters have no outlier mixture (gnss_outlier_prob is the
# particle filters' alone), so they are run on the Gaussian model only
CASES = [
    ("pf", 0.0),
    ("pf", 0.05),
    ("rbpf", 0.0),
    ("rbpf", 0.05),
    ("ekf", 0.0),
    ("ukf", 0.0),
]
CASE_IDS = [f"{m}-{'mixture' if p else 'gaussian'}" for m, p in CASES]


def _fuse(gnss_d: np.ndarray, sim, truth=None, smooth=False, **over):
    # the rule in every filter (by default the PF alone: [filter] gross_fixes)
    every = {"filter.gross_fixes": ["pf", "rbpf", "ekf", "ukf"]}
    cfg = load_config(None, {"filter.seed": 0, **every, **over})
    return fuse(
        cfg, sim.imu_t, sim.acc_x, sim.gnss_t, gnss_d, truth=truth or sim.truth, smooth=smooth
    )


def _run(gnss_d: np.ndarray, sim, truth=None, **over) -> dict:
    return _fuse(gnss_d, sim, truth, **over).summary


_CLEAN: dict = {}


def _clean(sim, method: str, prob: float = 0.0) -> dict:
    """The clean log's smoothed run of a filter, once for the module (three tests compare
    with it; its forward figures are those of the run without the smoother: the smoother
    replays the filter with its own random stream, bit for bit)."""
    key = (method, prob)
    if key not in _CLEAN:
        over = {"model.gnss_outlier_prob": prob, "filter.method": method}
        _CLEAN[key] = _fuse(sim.gnss_d, sim, smooth=True, **over).summary
    return _CLEAN[key]


@pytest.fixture(scope="module")
def sim():
    return simulate(load_config(None, {}).simulation, 1)


@pytest.mark.parametrize(("method", "prob"), CASES, ids=CASE_IDS)
def test_gross_outliers_are_rejected_counted_and_move_nothing(sim, method, prob):
    over = {"model.gnss_outlier_prob": prob, "filter.method": method}
    clean = _clean(sim, method, prob)
    d = sim.gnss_d.copy()
    for i, e in OUTLIERS.items():
        d[i] += e
    got = _fuse(d, sim, smooth=True, **over).summary
    # one 10 km outlier swung the default PF to -855 m (RMSE 727 m) and the RBPF, EKF and
    # UKF to 206 m; now: the clean log's RMSE (seed 1: PF 2.656 against 2.638 m, RBPF 2.627
    # against 2.625, EKF 2.685 against 2.683) and each outlier counted
    assert got["rmse_position_m"] < 1.02 * clean["rmse_position_m"] + 0.05, (got, clean)
    assert got["gnss_rejected"] - clean["gnss_rejected"] == len(OUTLIERS), got["gnss_rejected"]
    assert got["reseeds"] == clean["reseeds"] and got["gnss_outlier_releases"] == 0
    if prob == 0.0:
        assert clean["gnss_rejected"] == 0  # a consistent filter rejects nothing
    # the smoother smooths the filter that ran: the outliers are not used there either (one
    # 10 km fix in an RTS pass would pull the smoothed track by metres around it)
    sm, sm_clean = got["smoothed"]["rmse_position_m"], clean["smoothed"]["rmse_position_m"]
    assert sm < 1.02 * sm_clean + 0.05, (sm, sm_clean)


def _shifted_truth(sim, t_jump: float, jump: float) -> dict:
    tr = dict(sim.truth)
    tr["d"] = tr["d"] + np.where(tr["t"] >= t_jump, jump, 0.0)
    return tr


@pytest.mark.parametrize(("method", "prob"), CASES, ids=CASE_IDS)
def test_a_consistent_run_of_rejected_fixes_releases_the_lockout(sim, method, prob):
    # every fix from 80 s on lies 60 m further along (the track the fixes describe jumps, as
    # when the cloud is lost): the first are rejected, then the run agrees with itself and
    # the lockout is released onto it, once
    t_jump, jump = 80.0, 60.0
    d = sim.gnss_d + np.where(sim.gnss_t >= t_jump, jump, 0.0)
    truth = _shifted_truth(sim, t_jump, jump)
    over = {"model.gnss_outlier_prob": prob, "filter.method": method}
    run = _fuse(d, sim, truth, smooth=True, **over)
    got = run.summary
    # a run of GROSS_CONFIRM gross fixes (Gaussian), of gnss_gate_release + 1 read as
    # outliers (mixture), the last of them taken: every one but that last counted rejected
    run_len = GROSS_CONFIRM if prob == 0 else load_config(None, {}).filter.gnss_gate_release + 1
    assert got["gnss_outlier_releases"] == 1, got
    assert got["gnss_rejected"] == run_len - 1, got["gnss_rejected"]
    # a re-seed, listed with its reason (the PF under the mixture moves its cloud by the
    # mean innovation instead; every other filter re-initialises its position on the fix)
    reseeds = [r for r in got["reseeds"] if "on one track" in r["reason"]]
    assert len(reseeds) == (0 if (method, prob) == ("pf", 0.05) else 1), got["reseeds"]
    assert len(got["reseeds"]) == len(reseeds)
    if reseeds:
        assert t_jump < reseeds[0]["t_s"] < t_jump + (run_len + 1) * 0.25, reseeds
    # scored against the track the fixes describe, from 5 s after the jump (the run takes
    # at most 2.25 s at 4 Hz): as close to it as the clean run is to the truth (2.61 m)
    clean = _clean(sim, method, prob)
    t, d_est = run.result.t, run.result.mean[:, 0]
    after = t >= t_jump + 5.0
    track = np.interp(t[after], truth["t"], truth["d"])
    err = d_est[after] - track
    assert np.sqrt(np.mean(err**2)) < 1.5 * clean["rmse_position_m"] + 0.5, err
    # the smoother smooths the filter that ran, re-seed included: after the jump it is on
    # the new track as closely as the clean run's smoother is on the truth (a smoother that
    # carried the new track back across the re-seed, or took the rejected fixes, would not be)
    err_s = run.smoothed.mean[after, 0] - track
    sm_clean = clean["smoothed"]["rmse_position_m"]
    assert np.sqrt(np.mean(err_s**2)) < 1.5 * sm_clean + 0.5, err_s
    # and before the jump it is on the old one as the clean smoother is on the truth
    before = t < t_jump - 1.0
    err_b = run.smoothed.mean[before, 0] - np.interp(t[before], sim.truth["t"], sim.truth["d"])
    assert np.sqrt(np.mean(err_b**2)) < 1.5 * sm_clean + 0.5, err_b


@pytest.mark.parametrize("method", ["pf", "rbpf", "ekf", "ukf"])
def test_outliers_that_disagree_keep_the_lockout(sim, method):
    # twelve fixes in a row, each off by its own hundreds of metres: a run of rejected fixes
    # that is no track; none is taken, nothing re-seeds, the run is the clean one's
    rng = np.random.default_rng(3)
    d = sim.gnss_d.copy()
    burst = np.arange(200, 212)
    d[burst] += rng.choice([-1.0, 1.0], burst.size) * rng.uniform(100.0, 1000.0, burst.size)
    clean = _clean(sim, method)
    got = _run(d, sim, **{"filter.method": method})
    assert got["reseeds"] == clean["reseeds"]
    assert got["gnss_outlier_releases"] == 0 and got["gnss_rejected"] == burst.size, got
    assert got["rmse_position_m"] < 1.05 * clean["rmse_position_m"] + 0.1, (got, clean)


def test_the_rule_is_the_pfs_by_default_and_every_filters_on_request():
    # [filter] gross_fixes: the PF alone by default (the Kalman filters' and the RBPF's sigma
    # does not cover drive0708's misfits: the rule rejected 195 of its RTK fixes), any of the
    # four on request
    import math

    from pfnav.pipeline.filtering import build_filter

    for method in ("rbpf", "ekf", "ukf"):
        for rule, finite in (([], False), ([method], True)):
            cfg = load_config(None, {"filter.method": method, "filter.gross_fixes": rule})
            limit = build_filter(cfg, None, 0.0, 10.0).gross_limit
            assert math.isfinite(limit) == finite, (method, rule, limit)
    assert load_config(None, {}).filter.gross_fixes == ["pf"]
