"""Heavy-tailed GNSS (``gnss_outlier_prob > 0``) through every along-track filter and smoother,
and the PF smoother across a re-seed of its divergence monitor.

The reference for an outlier is the exact Kalman filter (and fixed-point smoother) of
``kalman_reference`` run on the same data without that fix: a filter that reads the fix as an
outlier must be, afterwards, the filter that never saw it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from kalman_reference import linear_model, reference_fixed_point, reference_kf

from pfnav.config import SimulationConfig
from pfnav.filters.kalman import KalmanFilter
from pfnav.filters.particle import ParticleFilter, ParticleFilterSettings, run_filter
from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
from pfnav.models.along_track import FIX_REJECTED, FIX_TAKEN, GS_REJECTED
from pfnav.sim.drive1d import simulate

OUTLIER_M = 60.0  # 120 σ of the fixes' white error, 2 σ of the model's outlier component


@pytest.fixture(scope="module")
def one_outlier():
    """The linear-Gaussian drive (S known, 0) with one fix at 8 s moved by 60 m."""
    sim = simulate(SimulationConfig(duration_s=25.0, scale_turn_on=0.0, scale_sigma=0.0), 7)
    gt, gd = sim.gnss_t, sim.gnss_d.copy()
    j = int(np.searchsorted(gt, 8.0))
    gd[j] += OUTLIER_M
    keep = np.ones(gt.size, dtype=bool)
    keep[j] = False
    # from the outlier on (where a filter that took it would be pulled) to the end
    after = np.arange(int(np.searchsorted(sim.imu_t, gt[j])), sim.imu_t.size)
    return sim, gt, gd, keep, after


def heavy_model(eps: float):
    return dataclasses.replace(linear_model(), gnss_outlier_prob=eps, gnss_outlier_sigma_m=30.0)


def _z_after(res_mean, ref_mean, ref_var, after):
    return np.max(np.abs(res_mean[after, 0] - ref_mean[after, 0]) / np.sqrt(ref_var[after, 0]))


@pytest.mark.parametrize("method", ["pf", "rbpf", "ekf", "ukf"])
def test_an_outlier_is_a_fix_never_seen(one_outlier, method):
    """PF and RBPF with the mixture likelihood (ε = 0.01), EKF and UKF with their gate: after
    the 60 m outlier each is the exact filter of the data without it. With ε = 0 (no gate)
    and the gross-fix rule off (it rejects a 120 σ fix in every filter, :func:`judge_fix`)
    the same filters are pulled far off it — the test can tell the two apart."""
    sim, gt, gd, keep, after = one_outlier
    var = np.full(gt.size, 0.25)
    ref_m, ref_v = reference_kf(sim.imu_t, sim.acc_x, gt[keep], gd[keep])

    def make(eps: float, gate: float, gross: bool = True):
        m = heavy_model(eps)
        monitor = {} if gross else {"monitor_fixes": 0}  # the monitor off: no fix is gross
        if method == "pf":
            st = ParticleFilterSettings(particles=2000, seed=1, **monitor)
            return ParticleFilter(m, st, 0.0, 0.0)
        if method == "rbpf":
            st = ParticleFilterSettings(particles=5, seed=1, **monitor)
            return RaoBlackwellisedParticleFilter(m, st, 0.0, 0.0)
        # a gate at 5 σ: the outlier out, every genuine fix of this drive in
        limit = None if gross else math.inf
        return KalmanFilter(m, method, gate=gate, d0=0.0, v0=0.0, gross_limit=limit)

    filt = make(0.01, 25.0)
    res = run_filter(filt, sim.imu_t, sim.acc_x, gt, gd, var)
    z = _z_after(res.mean, ref_m, ref_v, after)
    # S known makes the RBPF's particles and the Kalman filters exact (rounding); the PF's
    # Kalman means are exact given its acceleration draws, N = 2000: measured 0.003 σ
    assert z < (0.02 if method == "pf" else 1e-4), z
    if method in ("ekf", "ukf"):
        # 120 σ: gross before it is gated (judge_fix comes first), rejected and counted once
        assert res.gated + filt.gnss_state[GS_REJECTED] == 1
    pulled = run_filter(make(0.0, 0.0, gross=False), sim.imu_t, sim.acc_x, gt, gd, var)
    assert _z_after(pulled.mean, ref_m, ref_v, after) > 5.0  # measured 14–32 σ
    # with the rule on, ε = 0 and no gate: the 120 σ fix is gross in every filter, rejected
    # and counted, and the filter is again the one that never saw it
    robust = make(0.0, 0.0)
    res = run_filter(robust, sim.imu_t, sim.acc_x, gt, gd, var)
    assert robust.gnss_state[GS_REJECTED] == 1
    assert _z_after(res.mean, ref_m, ref_v, after) < (0.02 if method == "pf" else 1e-4)


@pytest.mark.parametrize(
    ("eps", "outlier"), [(1e-6, False), (0.01, True)], ids=["tiny-eps", "one-outlier"]
)
def test_rbpf_smoother_with_the_outlier_model_is_exact_smoothing(one_outlier, eps, outlier):
    """The RBPF's smoother replays each line's Kalman filter with the fixes its particle took:
    with S known that is the exact smoother of the filter that ran — fixed-point smoothing of
    the data without the fix it read as an outlier (before #22 the replay took every fix:
    pulled 14 σ), and with a tiny ε and no outlier the exact smoother of all the data."""
    sim, gt, gd, keep, _ = one_outlier
    if not outlier:
        gd = sim.gnss_d
        keep = np.ones(gt.size, dtype=bool)
    rb = RaoBlackwellisedParticleFilter(
        heavy_model(eps), ParticleFilterSettings(particles=5, seed=3), 0.0, 0.0, smooth=True
    )
    run_filter(rb, sim.imu_t, sim.acc_x, gt, gd, np.full(gt.size, 0.25))
    mean, std = rb.smoothed()
    for t in (3.0, 7.9, 8.1, 14.5, 24.9):
        k = int(np.searchsorted(sim.imu_t, t))
        m_fp, v_fp = reference_fixed_point(sim.imu_t, sim.acc_x, gt[keep], gd[keep], k)
        assert np.all(np.abs(mean[k, :4] - m_fp) <= 1e-6 * np.sqrt(v_fp) + 1e-9), t
        np.testing.assert_allclose(std[k, :4], np.sqrt(v_fp), rtol=1e-6, atol=1e-12)


def test_pf_smoother_with_the_outlier_model_is_smoothing_without_the_outlier(one_outlier):
    """The PF's smoother with the mixture: its fixed-point reference is the data without the
    outlier (the cloud read it as one, so its Kalman step left it out); statistically, as in
    test_smoothers (N = 5000: measured 0.03 σ, σ within 3 %)."""
    sim, gt, gd, keep, _ = one_outlier
    st = ParticleFilterSettings(particles=5000, seed=4, roughening=0.0)
    pf = ParticleFilter(heavy_model(0.01), st, 0.0, 0.0, smooth=True)
    run_filter(pf, sim.imu_t, sim.acc_x, gt, gd, np.full(gt.size, 0.25))
    mean, std = pf.smoothed()
    for t in (3.0, 7.9, 8.1, 14.5):
        k = int(np.searchsorted(sim.imu_t, t))
        m_fp, v_fp = reference_fixed_point(sim.imu_t, sim.acc_x, gt[keep], gd[keep], k)
        assert abs(mean[k, 0] - m_fp[0]) < 0.15 * np.sqrt(v_fp[0]), t
        assert abs(std[k, 0] ** 2 / v_fp[0] - 1.0) < 0.15, t


@pytest.fixture(scope="module")
def heavy_tail_run():
    """The heavy-tail-gps scenario (5 % of fixes off by N(0, 30²) m), 90 s, seed 3: the RBPF
    (N = 10) and the PF (N = 200), both smoothed."""
    from pfnav.filters.sequential import initial_guess
    from pfnav.models.along_track import AlongTrackModel
    from pfnav.montecarlo.scenarios import get_scenario

    cfg = get_scenario("heavy-tail-gps").config({"simulation.duration_s": 90.0})
    sim = simulate(cfg.simulation, 3)
    model = AlongTrackModel.from_config(cfg.model)
    d0, v0 = initial_guess(sim.gnss_t, sim.gnss_d)
    rb = RaoBlackwellisedParticleFilter(
        model, ParticleFilterSettings(particles=10, seed=3), d0, v0, smooth=True
    )
    res = run_filter(rb, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d)
    pf = ParticleFilter(model, ParticleFilterSettings(particles=200, seed=3), d0, v0, smooth=True)
    res_pf = run_filter(pf, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d)
    return sim, rb, res, pf, res_pf


def test_rbpf_line_replay_is_its_particle_under_the_outlier_mixture(heavy_tail_run):
    """Each line's Kalman filter, replayed with the fix decisions its particle made, ends where
    the particle ended (the smoother smooths the filter that ran); replayed with every fix,
    as before #22, it does not."""
    from pfnav.filters.particle_smoother import heaviest_lines

    sim, rb, _, _, _ = heavy_tail_run
    s_path, take, _ = rb._lines(16, 0.999)
    chosen, _ = heaviest_lines(rb.logw, 16, 0.999)
    cols = [0, 1, 2, 3, 5]  # d, v, a, b, e (S is given)
    # every line read some fixes as outliers (a verdict per fix, FIX_* of the model)
    assert (take == FIX_REJECTED).sum(axis=0).min() >= 5
    for j in (0, chosen.size - 1):
        kf = rb._line_filter(s_path[:, j], take[:, j])
        np.testing.assert_allclose(kf.x[cols], rb.x[chosen[j], cols], rtol=0, atol=1e-9)
        np.testing.assert_allclose(kf.p[np.ix_(cols, cols)], rb.p[chosen[j]][np.ix_(cols, cols)],
                                   rtol=1e-9, atol=1e-12)  # fmt: skip
        every = rb._line_filter(s_path[:, j], np.full_like(take[:, j], FIX_TAKEN))
        assert np.max(np.abs(every.x[cols] - rb.x[chosen[j], cols])) > 1e-3


def test_rbpf_smoother_on_heavy_tails_sits_with_the_pf_smoother(heavy_tail_run):
    """On the heavy-tail scenario the RBPF's smoother, with the outlier model, is as close to
    the truth as the PF's and well inside the forward error (seed 3: RMSE 0.92 m smoothed,
    the PF's 0.86 m, forward 1.63 m). Replaying every fix, as before #22, moves it by little
    on this short run (the Kalman filter's GNSS-error state soaks up most of an outlier taken
    as a fix) but is not the smoother of the filter that ran (the test above); over 20 seeds
    of the full scenario it cost 11 % (RMSE 1.90 m against 1.71 m, the PF's 1.71 m)."""
    sim, rb, res, pf, res_pf = heavy_tail_run
    d = sim.truth["d"]
    mean, std = rb.smoothed()
    m_pf, _ = pf.smoothed()

    def rmse(m):
        return float(np.sqrt(np.mean((m[:, 0] - d) ** 2)))

    assert rmse(mean) < 0.7 * rmse(res.mean), (rmse(mean), rmse(res.mean))
    assert abs(rmse(mean) - rmse(m_pf)) < 0.15 * rmse(m_pf), (rmse(mean), rmse(m_pf))
    assert rmse(m_pf) < 0.7 * rmse(res_pf.mean)
    cover = np.mean(np.abs(mean[:, 0] - d) <= 1.96 * std[:, 0])
    assert cover > 0.9, cover


def test_pf_outlier_lockout_release_follows_a_step_in_the_fixes():
    """A cloud that reads every fix as an outlier gets no pull back from the mixture; after
    ``outlier_release`` such fixes in a row the next is taken and the cloud moved onto it.
    Fixes that step by 100 m at 40 s (a datum change): the PF releases, is counted, and is
    with the stepped fixes within a few seconds; with the release at 10⁶ it stays behind."""
    from pfnav.models.along_track import GS_RELEASES, AlongTrackModel

    sim = simulate(SimulationConfig(duration_s=60.0), 2)
    gd = sim.gnss_d + np.where(sim.gnss_t >= 40.0, 100.0, 0.0)
    model = dataclasses.replace(AlongTrackModel(), gnss_outlier_prob=0.05)
    d_step = sim.truth["d"] + np.where(sim.imu_t >= 40.0, 100.0, 0.0)
    late = sim.imu_t > 45.0
    err = {}
    for release in (8, 10**6):
        st = ParticleFilterSettings(particles=200, seed=1, outlier_release=release)
        pf = ParticleFilter(model, st)
        res = run_filter(pf, sim.imu_t, sim.acc_x, sim.gnss_t, gd)
        err[release] = np.abs(res.mean[late, 0] - d_step[late]).max()
        if release == 8:
            assert pf.gnss_state[GS_RELEASES] >= 1
    assert err[8] < 5.0, err  # with the fixes again (their 2 m Gauss–Markov error)
    assert err[10**6] > 50.0, err  # locked out: still ~100 m behind


def test_pf_smoother_across_a_reseed():
    """A re-seed by the divergence monitor is no model's move: the PF's smoother restarts
    there (particle_smoother's docstring). Fixes 2 km off from 30 s on: the monitor re-seeds
    once; on each side the smoothed track is with its own fixes' frame, within its σ, and
    knows no less than the forward pass — neither the 2 km nor the km-wide spread of the
    re-seeded cloud leaks back before the re-seed."""
    from pfnav.filters.sequential import initial_guess
    from pfnav.models.along_track import AlongTrackModel

    sim = simulate(SimulationConfig(duration_s=60.0), 5)
    gd = sim.gnss_d + np.where(sim.gnss_t >= 30.0, 2000.0, 0.0)
    d0, v0 = initial_guess(sim.gnss_t, sim.gnss_d)
    pf = ParticleFilter(AlongTrackModel(), ParticleFilterSettings(particles=300, seed=2), d0, v0,
                        smooth=True)  # fmt: skip
    res = run_filter(pf, sim.imu_t, sim.acc_x, sim.gnss_t, gd)
    assert len(pf.reseeds) == 1 and 30.0 <= pf.reseeds[0]["t_s"] < 31.0, pf.reseeds
    mean, std = pf.smoothed()
    t_rs = pf.reseeds[0]["t_s"]
    frame = sim.truth["d"] + np.where(sim.imu_t >= t_rs, 2000.0, 0.0)
    before = (sim.imu_t > 2.0) & (sim.imu_t < t_rs - 0.5)
    after = sim.imu_t > t_rs + 5.0  # the re-seeded cloud settles on the fixes
    for side in (before, after):
        z = np.abs(mean[side, 0] - frame[side]) / std[side, 0]
        # seed 5: RMSE 1.1 m on either side, σ 1.6–1.9 m (the fixes' 2 m Gauss–Markov error)
        assert np.sqrt(np.mean((mean[side, 0] - frame[side]) ** 2)) < 3.0
        assert z.max() < 4.0 and np.mean(z < 1.96) > 0.9, (z.max(), np.mean(z < 1.96))
        assert np.all(std[side, 0] <= res.std[side, 0] * 1.01)
