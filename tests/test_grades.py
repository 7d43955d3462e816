"""The simulator's sensor grades and trajectories (:mod:`pfnav.sim.grades`) against facts
independent of it: the Allan deviation of the simulated sensors against the datasheets'
figures, the trajectories' kinematics against pfnav's mechanization, the receiver's declared
sigma against its real error; then one short end-to-end run per grade against #23's bars."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from pfnav.cli import app
from pfnav.nav.earth import radii_array
from pfnav.nav.mechanization import navigate
from pfnav.sensors.allan import allan_deviation, fit_allan
from pfnav.sim.drive3d import _imu_errors, simulate_drive_3d
from pfnav.sim.grades import GRADES, TRAJECTORIES, gm_allan_variance, graded_drive

runner = CliRunner()


def _ned_error_m(llh: np.ndarray, ref: np.ndarray) -> np.ndarray:
    r_n, r_e = radii_array(ref[:, 0])
    return np.stack(
        [
            (llh[:, 0] - ref[:, 0]) * (r_n + ref[:, 2]),
            (llh[:, 1] - ref[:, 1]) * (r_e + ref[:, 2]) * np.cos(ref[:, 0]),
            -(llh[:, 2] - ref[:, 2]),
        ],
        axis=1,
    )


def _at_rest(cfg, duration_s: float, rate_hz: float, seed: int):
    """The graded sensor's readings of zero motion (its errors alone) at ``rate_hz``."""
    cfg = cfg.model_copy(update={"imu_rate_hz": rate_hz})
    t = np.arange(int(duration_s * rate_hz)) / rate_hz
    zero = np.zeros((t.size, 3))
    f, w, _, _ = _imu_errors(cfg, t, zero, zero, np.random.default_rng(seed))
    return f, w


@pytest.mark.parametrize("grade", list(GRADES))
def test_simulated_white_noise_is_the_datasheets_random_walk(grade):
    # the published ARW [°/√h] and VRW [m/s/√h] (or noise density) are the white term N of
    # the Allan deviation, N/√τ; the fit over a 20 min record at 100 Hz: about 1200
    # one-second clusters, so N to ~2 % per axis and ~1.2 % over three; the in-run
    # Gauss–Markov adds under 1 % at τ ≤ 1 s (its σ_A² ≈ 2σ²τ/3τ_c). Bound: 5 %.
    g = GRADES[grade]
    cfg, _ = graded_drive(grade, "city")
    f, w = _at_rest(cfg, 1200.0, 100.0, seed=11)
    want = {"gyro": g.gyro_arw_dps_rthz, "acc": g.acc_vrw_ug_rthz * 1e-6 * 9.80665}
    got = {}
    for name, x, unit in (("gyro", w, math.degrees(1.0)), ("acc", f, 1.0)):
        n = [fit_allan(*allan_deviation(x[:, a] * unit, 100.0), 1200.0).white for a in range(3)]
        got[name] = float(np.mean(n))
    assert got["gyro"] == pytest.approx(want["gyro"], rel=0.05)
    assert got["acc"] == pytest.approx(want["acc"], rel=0.05)
    # and the units: the industrial grade's 0.15 °/√h is 0.0025 °/s/√Hz
    if grade == "industrial":
        assert got["gyro"] * 60.0 == pytest.approx(0.15, rel=0.05)


@pytest.mark.parametrize("grade", list(GRADES))
def test_simulated_in_run_bias_peaks_at_the_datasheets_stability(grade):
    # the in-run bias alone (white noise off), 1 Hz over 400 correlation times: its Allan
    # deviation peaks at the published in-run stability, near the assumed time of the
    # minimum. The closed form of the GM's Allan variance is checked against it too.
    # ~400 independent stretches: the peak to ~5 %; bound 12 %.
    g = GRADES[grade]
    cfg, _ = graded_drive(grade, "city")
    cfg = cfg.model_copy(update={"acc_noise_density": 0.0, "gyro_noise_density_dps": 0.0})
    span = 400.0 * cfg.gyro_bias_tau_s
    f, w = _at_rest(cfg, span, 1.0, seed=5)
    for x, want, sigma in (
        (np.degrees(w) * 3600.0, g.gyro_in_run_dph, cfg.gyro_bias_sigma_dps * 3600.0),
        (f / 9.80665 * 1e6, g.acc_in_run_ug, cfg.acc_bias_sigma / 9.80665 * 1e6),
    ):
        peaks, at = [], []
        for a in range(3):
            tau, adev = allan_deviation(x[:, a], 1.0, points=60)
            k = int(np.argmax(adev))
            peaks.append(adev[k])
            at.append(tau[k])
            # the closed form the grade's conversion rests on, at every τ
            model = np.sqrt([gm_allan_variance(s, sigma, cfg.gyro_bias_tau_s) for s in tau])
            mid = (tau > 2.0) & (tau < 4.0 * cfg.gyro_bias_tau_s)  # ≥ 100 clusters
            np.testing.assert_allclose(adev[mid], model[mid], rtol=0.25)
        assert np.mean(peaks) == pytest.approx(want, rel=0.12)
        assert 0.4 * g.allan_min_s < np.median(at) < 2.5 * g.allan_min_s


def test_highway_starts_cruising_with_few_turns_and_speed_changes():
    cfg, opts = graded_drive("consumer", "highway", duration_s=300.0)
    d = simulate_drive_3d(cfg, seed=2, options=opts)
    v = d.truth["speed"]
    assert v[0] == pytest.approx(25.0)  # at speed at the first sample
    assert v.min() > 20.0  # never a standstill, nor a crawl
    assert np.ptp(v) > 3.0  # it changes speed: what the clock can be read from
    # its first fix already moves at ~25 m/s (velocities 0.05 m/s white)
    assert abs(np.hypot(*d.gnss_vel_ned[0, :2]) - 25.0) < 1.0
    # few turns: the heading wanders by tens of degrees, never a corner
    yaw = np.unwrap(d.truth["rpy"][:, 2])
    assert np.ptp(yaw) < math.radians(120.0)
    rate = np.gradient(yaw, d.imu_t)
    assert np.abs(rate).max() < math.radians(3.0) + 1e-9
    # the city and the walk do stand still
    for traj in ("city", "walk"):
        c, o = graded_drive("consumer", traj, duration_s=120.0)
        s = simulate_drive_3d(c, seed=2, options=o).truth["speed"]
        assert s[0] == 0.0 and (s < 1e-6).sum() > 5 * c.imu_rate_hz


ERROR_FREE = {
    "acc_noise_density": 0.0,
    "acc_bias_turn_on": 0.0,
    "acc_bias_sigma": 0.0,
    "acc_scale_sigma": 0.0,
    "gyro_noise_density_dps": 0.0,
    "gyro_bias_sigma_dps": 0.0,
    "gyro_bias_turn_on_dps": 0.0,
    "gyro_scale_sigma": 0.0,
    "mount_rpy_deg": [0.0, 0.0, 0.0],
}


@pytest.mark.parametrize("traj", list(TRAJECTORIES))
def test_trajectory_kinematics_are_reproduced_by_the_mechanization(traj):
    # the IMU is the trajectory's inverse mechanization: error-free sensors (no vibration)
    # must navigate back onto the truth — over the highway's 3 km at 25 m/s, the city's
    # stops, turns and speed humps, the walk's steps
    cfg, opts = graded_drive("tactical", traj, duration_s=120.0)
    cfg = cfg.model_copy(update=ERROR_FREE)
    d = simulate_drive_3d(
        cfg, seed=4, options=replace(opts, vibration_acc=0.0, vibration_gyro_dps=0.0)
    )
    tr = d.truth
    if traj == "city":  # it goes over humps: 5 cm of rise and fall
        assert 0.02 < np.abs(tr["vel_ned"][:, 2]).max()
    q, v, p = navigate(d.imu_t, d.w_imu, d.f_imu, tr["q_nb"][0], tr["vel_ned"][0], tr["llh"][0])
    err = _ned_error_m(p, tr["llh"])
    # the existing drive reproduces to 2 cm over 1.8 km; the walk's sway rectifies to
    # 0.1 m of height over 180 s (tests/test_strapdown.py)
    assert np.abs(err[:, :2]).max() < 0.03
    assert np.abs(err[:, 2]).max() < (0.2 if traj == "walk" else 0.03)
    assert np.abs(v - tr["vel_ned"])[:, :2].max() < 2e-3


@pytest.mark.parametrize("factor", [0.5, 3.0])
def test_declared_sigma_is_the_true_one_times_the_factor(factor):
    # the fixes' real error against the antenna's truth: white 0.4 m + GM 0.15 m (τ 60 s) per
    # horizontal axis over 600 s. The GM is 12 % of the variance and its realised variance
    # over 10 correlation times is uncertain by ~±45 %: ±5 % of the total, ±2.5 % of the RMS.
    # Bound: 6 %.
    cfg, opts = graded_drive("industrial", "city", duration_s=600.0, gnss_sigma_factor=factor)
    d = simulate_drive_3d(cfg, seed=3, options=opts)
    e = _ned_error_m(d.gnss_llh, d.truth["gnss_llh"])
    rms = np.sqrt(np.mean(e**2, axis=0))
    np.testing.assert_allclose(d.gnss_std_ned[0] / rms, factor, rtol=0.06)
    # the velocities too: the written sigma is the factor times the true 0.05 m/s
    true_v = np.column_stack(
        [np.interp(d.gnss_t, d.imu_t, d.truth["vel_ned"][:, a]) for a in range(3)]
    )
    v_rms = np.sqrt(np.mean((d.gnss_vel_ned - true_v) ** 2))
    assert v_rms == pytest.approx(cfg.gnss_vel_sigma_mps, rel=0.1)


def test_simulate_grade_writes_logs_and_the_config_with_its_lever_arm(tmp_path):
    out = tmp_path / "sim"
    r = runner.invoke(
        app,
        ["simulate", "--grade", "industrial", "--trajectory", "city", "--duration", "60",
         "--gnss-sigma-factor", "2", "--out", str(out)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    for name in ("imu.csv", "gnss.pos", "truth.pos", "config.toml"):
        assert (out / name).stat().st_size > 0
    conf = tomllib.loads((out / "config.toml").read_text())
    assert conf == {
        "strapdown": {"lever_arm_frd_m": TRAJECTORIES["city"]["config"]["lever_arm_frd_m"]}
    }
    from pfnav.io.rtklib import read_rtklib_pos

    pos = read_rtklib_pos(out / "gnss.pos")
    # the declared sigma: 2 × √(0.4² + 0.15²) m
    assert np.median(pos.std_enu_m[:, 1]) == pytest.approx(2 * math.hypot(0.4, 0.15), rel=1e-3)
    # a receiver of speed and course: no vertical velocity, its declared sigma still there
    r = runner.invoke(
        app,
        ["simulate", "--grade", "consumer", "--trajectory", "highway", "--duration", "60",
         "--gnss-velocity", "speed-course", "--out", str(tmp_path / "sc")],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    sc = read_rtklib_pos(tmp_path / "sc" / "gnss.pos")
    assert np.all(sc.vel_enu_mps[:, 2] == 0.0) and np.all(sc.vel_std_enu_mps[:, 2] > 0)
    assert np.abs(pos.vel_enu_mps[:, 2]).max() > 0.0  # the Doppler one has it
    # the plain 3-D simulation writes its lever arm too (the simulator's, not pfnav's default)
    r = runner.invoke(
        app, ["simulate", "--model", "strapdown", "--duration", "60", "--out", str(tmp_path / "s")]
    )
    assert r.exit_code == 0, r.output
    assert "lever_arm_frd_m" in (tmp_path / "s" / "config.toml").read_text()
    # bad input: one line, exit 2
    bad_args = (
        ["--grade", "luxury"],
        ["--trajectory", "moon"],
        ["--grade", "tactical", "--duration", "5"],
        ["--gnss-sigma-factor", "2"],
        ["--gnss-velocity", "ned"],
        ["--grade", "consumer", "--gnss-velocity", "doppler"],
        ["--grade", "consumer", "--gnss-sigma-factor", "0"],
        ["--grade", "consumer", "--model", "along-track"],
    )
    for bad in bad_args:
        r = runner.invoke(app, ["simulate", *bad, "--out", str(tmp_path / "bad")])
        assert r.exit_code == 2, (bad, r.output)
        assert len(r.output.strip().splitlines()) == 1, r.output


def _run_3d(
    tmp_path, grade: str, traj: str, seed: int, receiver: tuple = (), duration: str = "90"
) -> dict:
    sim, run = tmp_path / "sim", tmp_path / "run"
    r = runner.invoke(
        app,
        ["simulate", "--grade", grade, "--trajectory", traj, "--duration", duration, "--seed",
         str(seed), *receiver, "--out", str(sim)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        app,
        ["run", "--config", str(sim / "config.toml"), "--imu", str(sim / "imu.csv"), "--gnss",
         str(sim / "gnss.pos"), "--truth", str(sim / "truth.pos"), "--outage", "40:15",
         "--smooth", "--quiet", "--no-figures", "--out", str(run)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    return json.loads((run / "summary.json").read_text())


# the highway for each grade (the case #23 found worse than the receiver): 90 s, one 15 s
# outage, the default 3-D filter through the files; one run per grade for both tests
@pytest.fixture(scope="module")
def highway_runs(tmp_path_factory):
    return {
        g: _run_3d(tmp_path_factory.mktemp(f"highway-{g}"), g, "highway", seed=1) for g in GRADES
    }


@pytest.mark.parametrize("grade", list(GRADES))
def test_default_3d_filter_beats_the_fixes_on_a_graded_highway(highway_runs, grade):
    s = highway_runs[grade]
    # #23's bar for the 3-D model: at most 0.8 × the fixes alone (measured 0.31-0.32)
    assert s["rmse_position_at_fixes_m"] <= 0.8 * s["rmse_gnss_only_m"]


# a 90 s highway's errors are dominated by the receiver's slow wander (τ 30 s): one run holds
# a few independent samples of it and its coverage is 0.89 or 1.00 by the draw
# (benchmarks/grades.py --seeds 6 --trajectories highway --duration 90 --outages 40: single
# seeds 0.87-1.00 forward, 0.91-1.00 smoothed; the means 0.964 and 0.98). The bars are on the
# coverage pooled over four seeds; the grades hardly differ here (the fixes decide), so one
@pytest.fixture(scope="module")
def consumer_highways(tmp_path_factory, highway_runs):
    runs = [highway_runs["consumer"]]
    runs += [
        _run_3d(tmp_path_factory.mktemp(f"highway-consumer-{s}"), "consumer", "highway", seed=s)
        for s in (2, 3, 4)
    ]
    return runs


def test_default_3d_filter_covers_95_percent_on_graded_highways(consumer_highways):
    runs = consumer_highways
    cov = np.mean([s["coverage_95_position"] for s in runs])
    assert 0.90 <= cov <= 0.99, [s["coverage_95_position"] for s in runs]
    # the summary splits it at the outage windows: their mixture is the whole
    for s in runs:
        for part in (s, s["smoothed"]):
            sp = part["coverage_95_position_split"]
            f = sp["share_in_outages"]
            assert 0.1 < f < 0.25  # 15 s of about 85 s after the start
            mix = f * sp["in_outages"] + (1 - f) * sp["outside_outages"]
            assert mix == pytest.approx(part["coverage_95_position"], abs=1e-9)


def test_default_3d_smoother_covers_95_percent_on_graded_highways(consumer_highways):
    # the pooled figure within the bar. Not each seed: a short run's smoothed coverage is
    # one draw of the receiver's slow wander (τ 30 s), 0.46-1.00 by the seed even for the
    # oracle filter told the simulator's own 0.15 m (1.000 on three of ten 180 s seeds, pooled
    # 0.90; the default's estimate, 0.20 m, pools 0.95)
    covs = [s["smoothed"]["coverage_95_position"] for s in consumer_highways]
    assert 0.85 <= np.mean(covs) <= 0.99, covs


def test_the_receivers_white_and_slow_error_are_told_apart(consumer_highways):
    # the simulated u-blox: 0.4 m white + 0.15 m Gauss–Markov per axis, reported as their
    # root sum square, 0.427 m. The white figure read from the fixes within 10 % of 0.4 (its
    # spread at 900 fixes about 3 %); the slow share the filter carries is the reported less
    # the white it can vouch for (two standard errors under the figure): never under the
    # truth's 0.15 by more than the spread allows, and never the whole 0.427 (which covered
    # everything: NEES 0.3, smoothed coverage 1.000 before)
    for s in consumer_highways:
        gm = s["gnss_gm_sigma_m"]
        assert gm["white_from_fixes_m"] == pytest.approx(0.4, rel=0.10), gm
        assert 0.12 <= gm["used"] <= 0.30, gm


def test_the_1d_random_walk_is_not_read_through_a_receivers_jitter(tmp_path):
    # a u-blox-class receiver (0.4 m white per axis at 10 Hz, 0.05 m/s Doppler): the walk of
    # the distance integrated from its speeds, 0.05·√0.1 = 0.016 m/√s, grows to 0.008 m² over
    # 32 s, against 0.32 m² of the positions' jitter in every difference, through which the
    # log's reading found 1 m/√s; the reported speeds' figure must stand
    sim, run = tmp_path / "sim", tmp_path / "run"
    r = runner.invoke(
        app,
        ["simulate", "--grade", "consumer", "--trajectory", "highway", "--duration", "90",
         "--seed", "1", "--out", str(sim)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    r = runner.invoke(
        app,
        ["run", "--config", str(sim / "config.toml"), "--imu", str(sim / "imu.csv"), "--gnss",
         str(sim / "gnss.pos"), "--model", "along-track", "--quiet", "--no-figures", "--out",
         str(run)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    rw = json.loads((run / "summary.json").read_text())["model_settings"]["gnss_rw_density"]
    assert rw["value"] == pytest.approx(0.05 * math.sqrt(0.1), rel=0.01), rw
    assert "speed sigma" in rw["source"]


def test_the_issues_car_over_declaring_speed_and_course_beats_its_receiver(tmp_path):
    # #23's other car: a consumer IMU on a highway, the u-blox declaring 3.4 × its σ and
    # giving a speed and a course (its file's vertical velocity 0 with a sigma). Before: 0.61
    # m at the fixes against 0.60 alone (the vertical 0 held the car level on the grades;
    # the state carried 1.4 m of the declared 1.45 m as wander). Now the vertical is read as
    # not measured and the wander bounded from the positions against the velocities (over
    # 180 s: a 90 s log with its window leaves too little unbroken track for τ = 30 s)
    s = _run_3d(
        tmp_path, "consumer", "highway", seed=1, duration="180",
        receiver=("--gnss-sigma-factor", "3.4", "--gnss-velocity", "speed-course"),
    )  # fmt: skip
    assert s["aiding"]["gnss_vertical_velocity"].startswith("not measured")
    gm = s["gnss_gm_sigma_m"]
    assert gm["why"].startswith("the wander the positions show") and gm["used"] < 0.6, gm
    # the 3-D bar, 0.8 × the fixes alone (measured 0.51 ×; 1.02 × before, over two 180 s seeds)
    assert s["rmse_position_at_fixes_m"] <= 0.8 * s["rmse_gnss_only_m"]


def test_a_vertical_velocity_that_is_always_zero_is_no_measurement():
    from types import SimpleNamespace

    from pfnav.pipeline.start_strapdown import flat_vertical_velocity

    rng = np.random.default_rng(0)
    v = np.column_stack([10 + rng.standard_normal(50), rng.standard_normal(50), np.zeros(50)])
    assert flat_vertical_velocity(SimpleNamespace(vel_enu_mps=v))  # a speed and a course
    doppler = v.copy()
    doppler[:, 2] = 0.05 * rng.standard_normal(50)
    assert not flat_vertical_velocity(SimpleNamespace(vel_enu_mps=doppler))
    # all three axes 0: a receiver holding a standstill, not a speed and a course
    assert not flat_vertical_velocity(SimpleNamespace(vel_enu_mps=np.zeros((50, 3))))
    assert not flat_vertical_velocity(SimpleNamespace(vel_enu_mps=v[:10]))  # too few
    assert not flat_vertical_velocity(SimpleNamespace(vel_enu_mps=None))
