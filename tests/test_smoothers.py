"""Smoothers: each given all the data, checked against an independent way to the same law."""

from __future__ import annotations

import numpy as np
import pytest
from kalman_reference import linear_model, reference_fixed_point, reference_kf

from pfnav.config import SimulationConfig
from pfnav.filters.kalman import KalmanFilter
from pfnav.sim.drive1d import simulate


@pytest.fixture(scope="module")
def linear_case():
    sim = simulate(SimulationConfig(duration_s=25.0, scale_turn_on=0.0, scale_sigma=0.0), 7)
    keep = ~((sim.gnss_t > 14.0) & (sim.gnss_t < 19.0))  # an outage: where smoothing pays
    return sim, sim.gnss_t[keep], sim.gnss_d[keep]


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_rts_equals_fixed_point_smoothing_on_the_linear_gaussian_case(linear_case, kind):
    sim, gt, gd = linear_case
    kf = KalmanFilter(linear_model(), kind, smooth=True)
    res = kf.process(sim.imu_t, sim.acc_x, gt, gd, np.full(gt.size, 0.5**2))
    mean, std = kf.smoothed()
    ref_mean, ref_var = reference_kf(sim.imu_t, sim.acc_x, gt, gd)
    # the forward pass is the reference filter; the smoother must then be the fixed-point one
    np.testing.assert_allclose(res.mean[:, :4], ref_mean, atol=1e-6)
    for t in (3.0, 14.5, 16.5, 18.9, 24.9):
        k = int(np.searchsorted(sim.imu_t, t))
        m_fp, v_fp = reference_fixed_point(sim.imu_t, sim.acc_x, gt, gd, k)
        sd = np.sqrt(v_fp)
        # the same Gaussian to rounding: means within 1e-6 of a σ, σ within 1e-6 relative
        assert np.all(np.abs(mean[k, :4] - m_fp) <= 1e-6 * sd + 1e-9), (t, mean[k, :4], m_fp)
        np.testing.assert_allclose(std[k, :4], sd, rtol=1e-6, atol=1e-12)
    # smoothing never knows less than filtering, and the last sample is the filter's
    assert np.all(std <= res.std + 1e-12)
    np.testing.assert_allclose(mean[-1], res.mean[-1], atol=1e-12)
    inside = (sim.imu_t > 15.0) & (sim.imu_t < 18.0)
    assert np.mean(std[inside, 0]) < 0.8 * np.mean(res.std[inside, 0])


@pytest.mark.parametrize("draws", ["independent", "common"])
def test_particle_smoother_converges_to_fixed_point_smoothing(linear_case, draws):
    from pfnav.filters.particle import ParticleFilter, ParticleFilterSettings, run_filter

    sim, gt, gd = linear_case
    st = ParticleFilterSettings(particles=20_000, roughening=0.0, acceleration_draws=draws, seed=11)
    pf = ParticleFilter(linear_model(), st, 0.0, 0.0, smooth=True)
    res = run_filter(pf, sim.imu_t, sim.acc_x, gt, gd, np.full(gt.size, 0.5**2))
    mean, std = pf.smoothed()
    # the replay is the forward run: at the last sample smoothing and filtering agree
    np.testing.assert_allclose(mean[-1], res.mean[-1], atol=1e-9)
    np.testing.assert_allclose(std[-1], res.std[-1], rtol=1e-9)
    # d, v, b (and a with independent draws; common draws leave the draw's share out of a's
    # spread, see test_linear_gaussian); measured at N = 20 000: within 0.06 σ in mean and
    # 5 % in variance (a: 11 %, the fast state whose lines resampling thins most); 0.1 σ and
    # 10 % (a: 20 %) leave room for Monte Carlo noise, not for a bias
    cols = [0, 1, 2, 3] if draws == "independent" else [0, 1, 3]
    var_tol = np.array([0.1, 0.1, 0.2, 0.1])
    for t in (3.0, 14.5, 16.5, 18.9, 24.9):
        k = int(np.searchsorted(sim.imu_t, t))
        m_fp, v_fp = reference_fixed_point(sim.imu_t, sim.acc_x, gt, gd, k)
        err = np.abs(mean[k, :4] - m_fp) / np.sqrt(v_fp)
        ratio = std[k, :4] ** 2 / v_fp
        assert np.all(err[cols] < 0.1), (t, err)
        assert np.all(np.abs(ratio[cols] - 1.0) < var_tol[cols]), (t, ratio)
    # the smoothed position never knows less than the filtered one (1 % for the mixture's
    # Monte Carlo spread), and inside the outage it knows much more
    assert np.all(std[:, 0] <= res.std[:, 0] * 1.01)
    inside = (sim.imu_t > 15.0) & (sim.imu_t < 18.0)
    assert np.mean(std[inside, 0]) < 0.8 * np.mean(res.std[inside, 0])


def test_rbpf_smoother_is_fixed_point_smoothing_on_the_linear_gaussian_case(linear_case):
    from pfnav.filters.particle import ParticleFilterSettings, run_filter
    from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter

    sim, gt, gd = linear_case
    rb = RaoBlackwellisedParticleFilter(
        linear_model(), ParticleFilterSettings(particles=20, seed=3), 0.0, 0.0, smooth=True
    )
    res = run_filter(rb, sim.imu_t, sim.acc_x, gt, gd, np.full(gt.size, 0.5**2))
    mean, std = rb.smoothed()
    # S known (0) makes every particle the exact filter, and its line's smoother the exact
    # smoother: equal to fixed-point smoothing to rounding, whatever N
    for t in (3.0, 14.5, 16.5, 18.9, 24.9):
        k = int(np.searchsorted(sim.imu_t, t))
        m_fp, v_fp = reference_fixed_point(sim.imu_t, sim.acc_x, gt, gd, k)
        assert np.all(np.abs(mean[k, :4] - m_fp) <= 1e-6 * np.sqrt(v_fp) + 1e-9), t
        np.testing.assert_allclose(std[k, :4], np.sqrt(v_fp), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(mean[-1], res.mean[-1], atol=1e-9)
    assert np.all(std <= res.std + 1e-9)


def test_rbpf_smoother_reads_each_line_through_its_resamplings():
    """With S uncertain and resampling forced at every step every line is stitched from many
    particles; traced through them, the lines' smoothers must still pin both ends of an
    outage, and agree with the EKF's smoother about the posterior."""
    from pfnav.filters.particle import ParticleFilterSettings, run_filter
    from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
    from pfnav.models.along_track import AlongTrackModel

    sim = simulate(SimulationConfig(duration_s=40.0), 6)
    keep = ~((sim.gnss_t > 20.0) & (sim.gnss_t < 32.0))
    gt, gd = sim.gnss_t[keep], sim.gnss_d[keep]
    st = ParticleFilterSettings(particles=30, seed=2, resample="always")
    rb = RaoBlackwellisedParticleFilter(AlongTrackModel(), st, smooth=True)
    res = run_filter(rb, sim.imu_t, sim.acc_x, gt, gd)
    assert res.resampled.all()
    mean, std = rb.smoothed()
    kf = KalmanFilter(AlongTrackModel(), "ekf", smooth=True)
    run_filter(kf, sim.imu_t, sim.acc_x, gt, gd)
    m_kf, s_kf = kf.smoothed()
    truth_d = sim.truth["d"]
    inside = (sim.imu_t > 21.0) & (sim.imu_t < 31.0)
    e_f = np.abs(res.mean[inside, 0] - truth_d[inside]).max()
    e_s = np.abs(mean[inside, 0] - truth_d[inside]).max()
    # seed 6: 8.6 m forward, 0.54 m smoothed (the EKF's smoother: 0.76 m)
    assert e_s < 0.2 * e_f, (e_s, e_f)
    # the same posterior to within its non-Gaussian part: measured 0.46 σ apart at most,
    # the σ themselves within 0.2 %
    assert np.max(np.abs(mean[:, 0] - m_kf[:, 0]) / s_kf[:, 0]) < 1.0
    np.testing.assert_allclose(std[inside, 0], s_kf[inside, 0], rtol=0.05)


@pytest.mark.parametrize("method", ["ekf", "pf", "rbpf"])
def test_run_smooth_end_to_end(short_drive_files, tmp_path, method):
    import json

    from typer.testing import CliRunner

    from pfnav.cli import app

    d, out = short_drive_files, tmp_path / "run"
    args = ["run", "--imu", d / "imu.csv", "--gnss", d / "gnss.csv", "--truth", d / "truth.csv"]
    args += ["--filter", method, "--outage", "15:15", "--smooth", "--out", out]
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    fwd = np.genfromtxt(out / "solution.csv", delimiter=",", names=True)
    sm = np.genfromtxt(out / "solution_smoothed.csv", delimiter=",", names=True)
    assert fwd.dtype.names == sm.dtype.names and fwd.size == sm.size
    # a particle smoother's mixture is a Monte Carlo estimate: 1 % of room for its spread
    rel = 0.0 if method == "ekf" else 0.01
    assert np.all(sm["d_std"] <= fwd["d_std"] * (1 + rel) + 1e-12)
    s = json.loads((out / "summary.json").read_text())
    o = s["outages"][0]
    # through a 15 s outage the smoother, pinned at both ends, stays far closer than the
    # forward pass drifts (seed 3: 1.56 m against an 11.6 m drift)
    assert o["smoothed_max_error_m"] < 0.5 * o["max_error_m"]
    assert s["smoothed"]["rmse_position_m"] < s["rmse_position_m"]
    assert 0.5 < s["smoothed"]["coverage_95_position"] <= 1.0


def test_strapdown_rbpf_smooth_end_to_end(tmp_path_factory):
    from typer.testing import CliRunner

    from pfnav.cli import app
    from pfnav.config import Simulation3DConfig
    from pfnav.sim.drive3d import simulate_drive_3d, write_drive_3d

    d = tmp_path_factory.mktemp("d3")
    out = tmp_path_factory.mktemp("o") / "o"
    write_drive_3d(simulate_drive_3d(Simulation3DConfig(duration_s=60.0), 2), d)
    args = ["run", "--model", "strapdown", "--filter", "rbpf", "--particles", "8"]
    args += ["--imu", d / "imu.csv", "--gnss", d / "gnss.pos", "--truth", d / "truth.pos"]
    args += ["--outage", "30:10", "--config", d / "config.toml"]
    r = CliRunner().invoke(app, [str(a) for a in args + ["--smooth", "--out", out]])
    assert r.exit_code == 0, r.output
    fwd = np.genfromtxt(out / "solution.csv", delimiter=",", names=True)
    sm = np.genfromtxt(out / "solution_smoothed.csv", delimiter=",", names=True)
    assert fwd.dtype.names == sm.dtype.names and fwd.size == sm.size
    import json

    s = json.loads((out / "summary.json").read_text())
    assert "smoothed" in s and np.isfinite(s["outages"][0]["smoothed_max_error_m"])
    # the horizontal error inside each solution's own 95 % circle, forward and smoothed
    assert 0.5 < s["coverage_95_position"] <= 1.0
    assert 0.5 < s["smoothed"]["coverage_95_position"] <= 1.0


def test_strapdown_rbpf_line_replay_is_its_particle():
    """A line replayed as one navigator, with the heading jitters it met at its resamplings,
    must end bit for bit where the RBPF's particle ended: the smoother smooths the particles
    the filter had, not look-alikes."""
    from pfnav.config import Simulation3DConfig, load_config
    from pfnav.filters.ins import OPT_ESS, line_records, smoother_records
    from pfnav.pipeline.filtering import _copy_start, _kernel, line_start
    from pfnav.pipeline.start_strapdown import start_ins
    from pfnav.pipeline.types import Fixes3D
    from pfnav.sim.drive3d import run_overrides, simulate_drive_3d

    d = simulate_drive_3d(Simulation3DConfig(duration_s=60.0), 3)
    cfg = load_config(None, run_overrides(d.config))
    vel_sd = np.full_like(d.gnss_vel_ned, cfg.simulation3d.gnss_vel_sigma_mps)
    fixes = Fixes3D(d.gnss_t, d.gnss_llh, d.gnss_vel_ned, d.gnss_std_ned, vel_sd)
    st = start_ins(cfg, d.imu_t, d.w_imu, d.f_imu, fixes, "rbpf", [], particles=12, seed=4)
    st.opts[OPT_ESS] = 1.01  # resample at every fix: every line crosses many particles
    start = _copy_start(st)
    n = st.p0.shape[1]
    lines = line_records(fixes.t.size, 12)
    _kernel(st, smoother_records(0, n), lines)
    n_res = int(lines[5][0])
    assert n_res > 50
    for final in (0, 5, 11):
        one, jitters = line_start(start, lines, final)
        assert np.count_nonzero(jitters[1]) > 0.9 * n_res
        _kernel(one, smoother_records(0, n), line_records(0, 1, *jitters))
        np.testing.assert_array_equal(one.llh[0], st.llh[final])
        np.testing.assert_array_equal(one.q[0], st.q[final])
        np.testing.assert_array_equal(one.p0[0], st.p0[final])


@pytest.mark.parametrize("method", ["ekf", "rbpf"])
def test_strapdown_rts_beats_the_forward_pass_inside_an_outage(method):
    from pfnav.config import Simulation3DConfig, load_config
    from pfnav.evaluate.outages import Outage
    from pfnav.pipeline.filtering import filter_ins
    from pfnav.pipeline.score import horizontal_error, window_max
    from pfnav.pipeline.start_strapdown import start_ins
    from pfnav.pipeline.types import Fixes3D
    from pfnav.sim.drive3d import run_overrides, simulate_drive_3d

    d = simulate_drive_3d(Simulation3DConfig(duration_s=240.0), 1)
    cfg = load_config(None, run_overrides(d.config))
    vel_sd = np.full_like(d.gnss_vel_ned, cfg.simulation3d.gnss_vel_sigma_mps)
    fixes = Fixes3D(d.gnss_t, d.gnss_llh, d.gnss_vel_ned, d.gnss_std_ned, vel_sd)
    outage = Outage(100.0, 30.0)
    sol = filter_ins(start_ins(cfg, d.imu_t, d.w_imu, d.f_imu, fixes, method, [outage]), True)
    sm = sol.smoothed
    assert sm is not None and sm.t.size == sol.t.size
    e = horizontal_error(sol, d.truth["t"], d.truth["llh"])
    e_s = horizontal_error(sm, d.truth["t"], d.truth["llh"])
    t0 = float(d.gnss_t[0])
    fwd_max, sm_max = window_max(sol.t, e, outage, t0), window_max(sm.t, e_s, outage, t0)
    # seed 1: 5.6 m forward, 2.3 m smoothed (the fixes' own 2 m Gauss-Markov error bounds
    # what either end of the window can pin)
    assert sm_max < 0.5 * fwd_max, (sm_max, fwd_max)
    ok = sol.t > sol.info["start_s"]
    assert np.sqrt(np.mean(e_s[ok] ** 2)) < np.sqrt(np.mean(e[ok] ** 2))
    # smoothed variances never exceed the forward ones (to rounding)
    assert np.all(sm.std[ok, :15] <= sol.std[ok, :15] * (1 + 1e-6) + 1e-12)
    # at the end of the log the smoother knows about what the filter knows: the last output
    # falls up to four samples before the log's end, whose fixes the smoother has and the
    # filter had not yet (seed 1: 1.4 cm apart)
    assert abs(e_s[-1] - e[-1]) < 0.05


def test_the_smoothing_bound_and_the_ekf_smoother_on_it():
    from pfnav.evaluate.bound import pcrlb
    from pfnav.evaluate.outages import apply_outages
    from pfnav.montecarlo.scenarios import get_scenario
    from pfnav.pipeline.run import fuse_simulated

    sc = get_scenario("paper")
    cfg, o = sc.config(), sc.outage
    b = pcrlb(cfg, 10, lambda gt: apply_outages(gt, [o], cfg.simulation.duration_s), 1, True)
    t, fwd, sm = b["t"], b["pcrlb_position_m"], b["pcrlb_smoothed_position_m"]
    a, z = o.window(0.0)
    inside = (t >= a) & (t <= z)
    # the data after an instant can only add information; at the end there is none after
    assert np.all(sm <= fwd * (1 + 1e-9)) and sm[-1] == pytest.approx(fwd[-1])
    # both ends of the window pin it: the smoothing bound inside stays near the fixes' own
    # error, the forward one grows to the window's end (10 runs: 1.7 m against 5.1 m)
    assert sm[inside].max() < 0.5 * fwd[inside].max()
    err = []
    for seed in range(1, 11):
        run = fuse_simulated(
            sc.config({"filter.method": "ekf", "filter.seed": seed}), seed, [o], True
        )
        d = np.interp(run.result.t, run.truth["t"], run.truth["d"])
        err.append(run.smoothed.mean[:, 0] - d)
    # each run's mean over the window of e²/bound²: their mean over the runs, with its standard
    # error from the runs themselves. On the scenario's drives the bound is the reference
    # process's (pfnav.evaluate.bound: a yardstick, not a floor; the floor is held on that
    # process's own data in tests/test_bound.py); the RTS-smoothed EKF sits on it (20 seeds:
    # 0.99 in RMSE), so the ratio must be 1 within 3 standard errors and a 10 % allowance for
    # the difference between the processes
    per_run = np.mean(np.square(err)[:, inside] / sm[inside] ** 2, axis=1)
    ratio, se = float(per_run.mean()), float(per_run.std(ddof=1) / np.sqrt(per_run.size))
    assert abs(ratio - 1.0) < 3.0 * se + 0.1, (ratio, se)


def test_linear_part_matrices_are_what_the_particle_kernels_do_to_the_covariance():
    """The PF smoother takes F and Q of the cloud's shared (d, v, e) part from the model's
    ``linear_part_matrices``; they must be what the forward kernels do to the covariance."""
    from pfnav.models.along_track import (
        N_GNSS_STATE,
        AlongTrackModel,
        gnss_update_particles,
        linear_part_matrices,
        transition_particles,
    )

    theta = AlongTrackModel().theta
    a = np.random.default_rng(0).standard_normal((3, 3))
    cov0 = a @ a.T + np.eye(3)
    f, q = np.zeros((3, 3)), np.zeros((3, 3))
    # the motion over a step
    x, logw, cov = np.zeros((4, 6)), np.zeros(4), cov0.copy()
    rng = np.random.default_rng(1)
    transition_particles(x, logw, cov, 0.01, 0.0, 0.0, 1.0, True, theta, True, True, rng)
    linear_part_matrices(True, 0.01, 0.0, theta, False, f, q)
    np.testing.assert_allclose(cov, f @ cov0 @ f.T + q, rtol=1e-12, atol=1e-14)
    # a fix: the GNSS error's move, then the update, as recorded
    cov = cov0.copy()
    gs = np.zeros(N_GNSS_STATE)
    gs[0] = -0.2  # the last fix 0.2 s before this one
    rec = (np.empty((1, 3, 3)), np.empty((1, 2)), np.empty((1, 3)), np.empty((1, 4)),
           np.zeros(1, dtype=bool))  # fmt: skip
    tau, r = 0.004, 0.25
    args = (np.array([0.0]), np.array([tau]), np.array([1.0]), np.array([r]), np.zeros(1))
    args += (gs, theta)
    gnss_update_particles(
        x, logw, cov, *args, 8, np.inf, np.zeros((3, 0)), rng, rec, np.empty((0, 2))
    )
    np.testing.assert_array_equal(rec[0][0], cov0)
    linear_part_matrices(False, rec[1][0, 0], rec[1][0, 1], theta, False, f, q)
    pm = f @ cov0 @ f.T + q
    h = np.array([1.0, tau, 1.0])
    gain = pm @ h / (h @ pm @ h + r)
    np.testing.assert_allclose(rec[2][0], gain, rtol=1e-12)
    np.testing.assert_allclose(cov, pm - np.outer(gain, h @ pm), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("method", ["pf", "rbpf", "ekf"])
def test_smoothing_a_run_fed_in_blocks_is_smoothing_it_whole(linear_case, method):
    """The filters take a log in blocks (online use, progress); their smoothers keep records
    per block: fed in four blocks, the smoothed solution must be the whole run's, bit for bit
    up to the summation order."""
    from pfnav.filters.particle import ParticleFilter, ParticleFilterSettings
    from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
    from pfnav.models.along_track import AlongTrackModel

    sim, gt, gd = linear_case
    var = np.full(gt.size, 0.5**2)

    def make():
        # resampling at every step: the records' resampling slots cross the blocks' edges
        n = 200 if method == "pf" else 20
        st = ParticleFilterSettings(particles=n, seed=5, resample="always")
        model = AlongTrackModel()
        if method == "pf":
            return ParticleFilter(model, st, 0.0, 0.0, smooth=True)
        if method == "rbpf":
            return RaoBlackwellisedParticleFilter(model, st, 0.0, 0.0, smooth=True)
        return KalmanFilter(model, "ekf", d0=0.0, v0=0.0, smooth=True)

    whole = make()
    whole.process(sim.imu_t, sim.acc_x, gt, gd, var)
    m_whole, s_whole = whole.smoothed()
    parts = make()
    edges = np.linspace(0, sim.imu_t.size, 5).astype(int)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        t_hi = sim.imu_t[b - 1]
        t_lo = -np.inf if a == 0 else sim.imu_t[a - 1]
        sel = (gt > t_lo) & (gt <= t_hi) if b < sim.imu_t.size else gt > t_lo
        parts.process(sim.imu_t[a:b], sim.acc_x[a:b], gt[sel], gd[sel], var[sel])
    m_parts, s_parts = parts.smoothed()
    np.testing.assert_allclose(m_parts, m_whole, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(s_parts, s_whole, rtol=1e-9, atol=1e-12)
