"""The reduction's acceleration error read from a log (pfnav.nav.reduction.acceleration_error)
and the 1-D consistency monitor (pfnav.pipeline.consistency.consistency_summary), against
what was injected."""

import math

import numpy as np
import pytest

from pfnav.nav.reduction import acceleration_error
from pfnav.pipeline.consistency import consistency_summary
from pfnav.sensors.gauss_markov import simulate_gauss_markov


def _drive(seed: int, gm_sigma: float, gm_tau: float, white: float, duration: float = 2400.0):
    """A smooth speed profile, its forward specific force with a Gauss–Markov error (the
    road's grade) and white noise added at 100 Hz, and 4 Hz speeds with 5 cm/s errors."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 0.01)
    v = 10.0 + 4.0 * np.sin(2 * np.pi * t / 90.0) + 2.0 * np.sin(2 * np.pi * t / 23.0)
    acc = np.gradient(v, t)
    err = simulate_gauss_markov(t, gm_sigma, gm_tau, rng) if gm_sigma > 0 else 0.0
    f = acc + err + white / np.sqrt(0.01) * rng.standard_normal(t.size)
    tf = t[::25]
    speed = v[::25] + 0.05 * rng.standard_normal(tf.size)
    return t, f, tf, speed


def test_grade_like_error_recovered():
    # 2400 s hold ~160 correlation times of 15 s: the variance's relative standard error is
    # about √(2/160) = 11 % (σ: 6 %), the correlation time's about twice that; the tolerances
    # are three of them
    t, f, tf, speed = _drive(3, 0.35, 15.0, 0.03)
    e = acceleration_error(t, f, tf, speed)
    assert e is not None
    assert e.sigma == pytest.approx(0.35, rel=0.2)
    assert e.tau_s == pytest.approx(15.0, rel=0.6)
    assert abs(e.mean) < 0.1


def test_white_error_is_not_read_as_a_bias():
    # a white error of 0.15 m/s²/√Hz (a walker's steps) and no slow part: the fitted
    # Gauss–Markov part stays below a tenth of the white part, which is recovered (the mean
    # of 1 s of it: 0.15 m/s², with the speeds' share, 0.05·√2 m/s² over 1 s)
    t, f, tf, speed = _drive(4, 0.0, 1.0, 0.15)
    e = acceleration_error(t, f, tf, speed)
    assert e.sigma < 0.02
    assert e.white == pytest.approx(np.hypot(0.15, 0.05 * np.sqrt(2)), rel=0.1)


def test_outage_fixes_are_not_read():
    t, f, tf, speed = _drive(5, 0.35, 15.0, 0.03, duration=300.0)
    use = np.ones(tf.size, bool)
    assert acceleration_error(t, f, tf, speed, use) is not None
    use[tf > 50.0] = False  # 50 s of fixes: fewer windows than a fit needs
    assert acceleration_error(t, f, tf, speed, use) is None


def test_consistency_of_chi2_draws():
    # 4 Hz updates for 1200 s (40 windows of 120): a consistent filter's NIS is χ²₁, its
    # windows' mean inside the 95 % band but for about 5 % of them (binomial over 40: at most
    # 6 outside with probability 0.99); NIS four times too large asks for σ twice as large
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 1200.0, 0.25)
    nis = rng.standard_normal(t.size) ** 2
    c = consistency_summary(t, nis)
    assert c["updates"] == t.size and c["windows"] == 40
    assert c["nis_per_dof"] == pytest.approx(1.0, abs=0.1)
    assert c["windows_outside_chi2_95"] <= 6 / 40
    big = consistency_summary(t, 4.0 * nis)
    assert big["windows_outside_chi2_95"] > 0.9
    assert big["nis_sigma_factor_final"] == pytest.approx(2.0, rel=0.25)
    assert big["sigma_factor_final"] == 1.0  # nothing applied


def test_speed_integral_random_walk_read_against_the_positions():
    # a 10 m/s drive on a gentle curve, 4 Hz positions with 1 cm white noise, the distance
    # integrated from speeds with a random walk of 0.01 m/√s: 2000 s hold ~60 independent
    # 32 s stretches at the longest lag (many more at the short ones): the fitted slope's
    # relative error is about 15 % in q², 8 % in q; the tolerance 25 % is three of them
    from pfnav.nav.reduction import AlongTrack, speed_integral_rw

    rng = np.random.default_rng(5)
    t = np.arange(0.0, 2000.0, 0.25)
    s_true = 10.0 * t
    ang = s_true / 2000.0  # a 2 km radius
    enu = np.column_stack([2000.0 * np.sin(ang), 2000.0 * (1 - np.cos(ang)), 0 * t])
    enu += 0.01 * rng.standard_normal(enu.shape)
    d = s_true + np.cumsum(0.01 * np.sqrt(0.25) * rng.standard_normal(t.size))
    track = AlongTrack(t, d - d[0], np.full(t.size, 10.0), enu, (0.0, 0.0, 0.0), None)
    assert speed_integral_rw(track) == pytest.approx(0.01, rel=0.25)
    # no random walk: what is read is small against it
    flat = AlongTrack(t, s_true, np.full(t.size, 10.0), enu, (0.0, 0.0, 0.0), None)
    assert speed_integral_rw(flat) < 0.004


def test_a_standstill_adds_no_distance_from_velocity_noise():
    # a car standing 60 s, driving 60 s at 10 m/s, standing 60 s; 10 Hz velocities with
    # 0.05 m/s white noise per axis. Their norm reads 0.08 m/s at rest (1.6 σ: 9.6 m over the
    # two stops); the speed along the direction of travel has the noise's zero mean there: the
    # distance's error is then the random walk, 0.05·√(0.1·180) ≈ 0.2 m at the end (1 m is 5 σ)
    from pfnav.config import GnssConfig
    from pfnav.io.records import GnssFixes
    from pfnav.nav.reduction import along_track, track_speed

    rng = np.random.default_rng(2)
    t = 1.4e9 + np.arange(0.0, 180.0, 0.1)
    moving = (t - t[0] >= 60.0) & (t - t[0] < 120.0)
    v_true = np.where(moving, 10.0, 0.0)
    east = np.concatenate([[0.0], np.cumsum(0.5 * (v_true[1:] + v_true[:-1]) * 0.1)])
    vel = np.column_stack([v_true, 0 * t, 0 * t]) + 0.05 * rng.standard_normal((t.size, 3))
    lat = 40.0 + 0 * t
    lon = 8.0 + east / (6378137.0 * math.cos(math.radians(40.0))) * 180.0 / math.pi
    fixes = GnssFixes(t, lat, lon, 0 * t, np.ones(t.size, int), np.full((t.size, 3), 0.02),
                      vel, np.full((t.size, 3), 0.05))  # fmt: skip
    tr = along_track(fixes, GnssConfig())
    assert abs(tr.d[-1] - east[-1]) < 1.0, tr.d[-1] - east[-1]
    # the norm's bias, which this removes, is there to remove
    speed = np.linalg.norm(vel, axis=1)
    by_norm = float(np.sum(0.5 * (speed[1:] + speed[:-1]) * 0.1))
    assert by_norm - east[-1] > 5.0
    # in motion the speed is the norm (a walker's sway is along-track to its accelerometer)
    s = track_speed(t, vel, 0.05)
    np.testing.assert_array_equal(s[moving][20:-20], np.linalg.norm(vel, axis=1)[moving][20:-20])


def test_a_gap_is_bridged_by_the_arc_its_ends_span():
    # the positions' reading of a gap: exact on a straight road and on a circular bend
    # (90° of a 50 m radius: π·50/2), the chord where an end is too slow to have a course
    from pfnav.nav.reduction import bridge_distance

    a, b = np.array([0.0, 0.0, 0.0]), np.array([30.0, 40.0, 0.0])
    v = np.array([6.0, 8.0, 0.0])
    assert bridge_distance(a, b, v, v) == pytest.approx(50.0)
    r = 50.0
    got = bridge_distance(np.zeros(3), np.array([r, r, 0.0]), np.array([0.0, 10.0, 0.0]),
                          np.array([10.0, 0.0, 0.0]))  # fmt: skip
    assert got == pytest.approx(math.pi * r / 2.0, rel=1e-12)
    slow = bridge_distance(np.zeros(3), np.array([r, r, 0.0]), np.array([0.0, 0.1, 0.0]),
                           np.array([10.0, 0.0, 0.0]))  # fmt: skip
    assert slow == pytest.approx(math.hypot(r, r))
