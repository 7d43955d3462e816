"""The noise densities pfnav reads from a log (pfnav.sensors.noise) against simulated sensors
whose white noise is known."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pfnav.config import Simulation3DConfig
from pfnav.sensors.noise import white_noise_density
from pfnav.sim.drive3d import simulate_drive_3d, walking_config


@pytest.mark.parametrize("rate_hz", [100.0, 200.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_white_noise_under_motion_is_recovered(rate_hz, seed):
    # three axes of white noise of known densities on top of a motion of up to 1 unit at up
    # to 1 Hz each (a car's specific force: a few m/s² within a second)
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 600.0, 1.0 / rate_hz)
    q = np.array([0.01, 0.02, 0.03])  # units/√Hz; the median axis is 0.02
    motion = sum(a * np.sin(2 * math.pi * f * t + p) for a, f, p in rng.uniform(0, 1, (6, 3)))
    x = motion[:, None] + q * math.sqrt(rate_hz) * rng.standard_normal((t.size, 3))
    assert white_noise_density(t, x) == pytest.approx(0.02, rel=0.05)


@pytest.mark.parametrize("walker", [False, True])
def test_simulated_drive_and_walk_noise_is_recovered(walker):
    # the 3-D simulator's IMU (turns, grades, steps and stops): within 10 % of the densities
    # it was given, the motion's own content in the 0.1 s window included
    cfg = walking_config(duration_s=300.0) if walker else Simulation3DConfig(duration_s=300.0)
    d = simulate_drive_3d(cfg, seed=3)
    acc = white_noise_density(d.imu_t, d.f_imu)
    gyro = math.degrees(white_noise_density(d.imu_t, d.w_imu))
    assert acc == pytest.approx(cfg.acc_noise_density, rel=0.1)
    assert gyro == pytest.approx(cfg.gyro_noise_density_dps, rel=0.1)


def test_too_short_a_log_says_so():
    t = np.arange(0.0, 0.5, 0.01)
    assert math.isnan(white_noise_density(t, np.zeros((t.size, 3))))


def _fixes(seed, white, gm, rate_hz=10.0, vel_sigma=0.05, duration_s=180.0):
    # a track at 9-65 m/s that speeds up, slows and turns (accelerations up to 8 m/s²: harder
    # than a car), its fixes' error white + Gauss–Markov (τ 30 s) per axis, velocities with
    # white noise
    from pfnav.sensors.gauss_markov import simulate_gauss_markov

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / rate_hz)
    w = 2 * math.pi / np.array([40.0, 25.0])
    amp = np.array([[300.0, 150.0], [120.0, 60.0]])
    pos = (
        20.0 * t[:, None] * np.array([0.6, 0.8])
        + np.column_stack(
            [
                amp[0, i] / w[0] * np.sin(w[0] * t) + amp[1, i] / w[1] * np.cos(w[1] * t)
                for i in (0, 1)
            ]
        )
        / 10.0
    )
    vel = (
        20.0 * np.array([0.6, 0.8])
        + np.column_stack(
            [amp[0, i] * np.cos(w[0] * t) - amp[1, i] * np.sin(w[1] * t) for i in (0, 1)]
        )
        / 10.0
    )
    err = white * rng.standard_normal(pos.shape)
    if gm > 0:
        err += np.column_stack([simulate_gauss_markov(t, gm, 30.0, rng) for _ in (0, 1)])
    return t, pos + err, vel + vel_sigma * rng.standard_normal(vel.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_velocity", [True, False])
def test_the_fixes_white_jitter_is_told_from_their_slow_wander(seed, with_velocity):
    # a u-blox-class receiver: 0.4 m white and 0.15 m slow per axis at 10 Hz. 1800 fixes give
    # the lag-1 moment with a spread of about √(5/(2·1800)) ≈ 4 % in σ² (2 % in σ) with the
    # velocities; the second differences' combination spreads about twice as much. 10 %
    from pfnav.sensors.noise import fix_white_sigma

    t, pos, vel = _fixes(seed, 0.4, 0.15)
    got, info = fix_white_sigma(t, pos, vel if with_velocity else None)
    assert got == pytest.approx(0.4, rel=0.10), info
    want = "velocity-corrected differences" if with_velocity else "second differences"
    assert info["method"] == want


@pytest.mark.parametrize("with_velocity", [True, False])
def test_a_slow_error_alone_is_not_read_as_white(with_velocity):
    # a 2 m Gauss–Markov wander and no jitter: its increments are independent, so the white
    # figure stays near 0 (expected 0; its sampling spread at 1800 fixes is under 0.1 m)
    from pfnav.sensors.noise import fix_white_sigma

    t, pos, vel = _fixes(4, 0.0, 2.0)
    got, _ = fix_white_sigma(t, pos, vel if with_velocity else None)
    assert got < 0.15


def test_the_white_figure_ignores_a_few_jumps_and_says_when_it_cannot_be_read():
    from pfnav.sensors.noise import fix_white_sigma

    t, pos, vel = _fixes(5, 0.4, 0.15)
    jumped = pos.copy()
    jumped[::97] += 30.0  # an outlier every ten seconds
    got, _ = fix_white_sigma(t, jumped, vel)
    assert got == pytest.approx(0.4, rel=0.10)
    # velocities missing in every third row leave too few neighbouring differences with
    # them: the second differences give the figure instead
    holes = vel.copy()
    holes[::3] = np.nan
    got, info = fix_white_sigma(t, pos, holes)
    assert info["method"] == "second differences" and got == pytest.approx(0.4, rel=0.10)
    # too few fixes, or fixes at no common spacing: no figure (the caller takes all as slow)
    assert math.isnan(fix_white_sigma(t[:15], pos[:15], vel[:15])[0])
    uneven = np.cumsum(np.where(np.arange(t.size) % 2 == 0, 0.1, 1.0))  # 0.1 s, 1 s, …
    assert math.isnan(fix_white_sigma(uneven, pos, vel)[0])


def _slow_bounds(white, gm, seeds, duration_s=180.0, declared_white=None):
    """fix_slow_sigma's bound over seeds of _fixes' track, two 15 s windows cut out (the
    chains a run's windows leave), given the white figure 2.5 % under the truth (a low
    figure, as the caller passes it)."""
    from pfnav.sensors.noise import fix_slow_sigma

    out = []
    for seed in seeds:
        t, pos, vel = _fixes(seed, white, gm, duration_s=duration_s)
        keep = ~(((t >= 60) & (t < 75)) | ((t >= 120) & (t < 135)))
        hi, info = fix_slow_sigma(t[keep], pos[keep], vel[keep], 30.0, 0.975 * white)
        assert info["method"] == "positions against the integrated velocities", info
        out.append(hi)
    return np.array(out)


def test_the_fixes_slow_wander_is_bounded_from_their_velocities():
    # #23's car: 0.4 m white + 0.15 m slow, declared 1.45 m (the state would carry 1.4 m of
    # wander). Over 40 seeds × 180 s the bound errs high — below the true 0.15 m on at most
    # 5 % (a 2σ one-sided bound: 2.5 % nominal, measured 2 % on 200 seeds) — and stays near
    # it (median measured 0.36 m: well under the 1.4 m the declared figure would give)
    small = _slow_bounds(0.4, 0.15, range(40))
    assert np.mean(small < 0.15) <= 0.05
    assert np.median(small) < 0.5
    # an honest 2 m wander with 0.1 m of jitter: the bound does not cut it (below 2 m on
    # 1.5 % of 200 seeds) — a receiver's true σ is never taken away
    big = _slow_bounds(0.1, 2.0, range(40))
    assert np.mean(big < 2.0) <= 0.05


def test_velocities_made_from_the_positions_vouch_for_no_wander():
    # central differences of the positions as the "velocity": p − ∫v holds no wander at
    # all, and the ratio of the differences' variance to their anticovariance (4/3 for
    # white positions) says so: no figure, not a bound of zero
    from pfnav.sensors.noise import fix_slow_sigma

    t, pos, vel = _fixes(3, 0.4, 2.0)
    derived = np.gradient(pos, t, axis=0)
    hi, info = fix_slow_sigma(t, pos, derived, 30.0, 0.39)
    assert math.isnan(hi) and info["method"] == "velocities that follow the positions", info
    assert info["ratio"] == pytest.approx(4.0 / 3.0, rel=0.1)
    # too short a track for the correlation time (two of them at least)
    hi, info = fix_slow_sigma(t[:700], pos[:700], vel[:700], 30.0, 0.39)
    assert math.isnan(hi) and info["method"].startswith("too little unbroken track"), info


def test_the_slow_bound_reads_late_velocities_at_their_time_and_survives_holes():
    from pfnav.sensors.noise import fix_slow_sigma

    t, pos, vel = _fixes(6, 0.4, 0.15, duration_s=300.0)
    base, _ = fix_slow_sigma(t, pos, vel, 30.0, 0.39)
    # velocities 0.3 s late (a receiver's filter): each row's is the one 0.3 s before; read
    # at the time they describe the bound is as before, taken at face value the speed
    # changes (up to 8 m/s² here) leave metres in p − ∫v
    late = np.column_stack([np.interp(t - 0.3, t, vel[:, j]) for j in range(2)])
    fixed, _ = fix_slow_sigma(t, pos, late, 30.0, 0.39, velocity_lag_s=0.3)
    naive, _ = fix_slow_sigma(t, pos, late, 30.0, 0.39)
    assert fixed == pytest.approx(base, rel=0.2)
    assert naive > 2.0 * fixed
    # no row with both velocity axes: no figure, and no crash
    half = vel.copy()
    half[::2, 0] = np.nan
    half[1::2, 1] = np.nan
    hi, info = fix_slow_sigma(t, pos, half, 30.0, 0.39)
    assert math.isnan(hi) and info["method"] == "too few fixes with velocities"


def _carried_walk(lag_s: float, sway_mps: float, tau_s: float, seed: int, duration_s: float = 240):
    """A walker at 1.3 m/s on a winding path carrying the sensor and the antenna in one hand;
    the hand's heading follows the course ``lag_s`` late (plus a mount yaw and a gyro bias)
    and the hand sways sideways with a first-order Gauss–Markov velocity (σ ``sway_mps``,
    τ ``tau_s``), which the fixes' velocity carries. Returns the IMU's times and z rate,
    the fixes' times and north/east velocities (5 Hz, 2 cm/s of noise)."""
    rng = np.random.default_rng(seed)
    dt = 0.01
    t = np.arange(0.0, duration_s, dt)
    # the path: turns of ±60° every 7-17 s
    chi = 1.0 * np.sin(2 * np.pi * t / 17.0) + 0.6 * np.sin(2 * np.pi * t / 7.3 + 1.0)
    a = math.exp(-dt / tau_s)
    e = rng.normal(0.0, sway_mps * math.sqrt(1 - a * a), t.size)
    u = np.empty(t.size)
    u[0] = rng.normal(0.0, sway_mps)
    for k in range(1, t.size):
        u[k] = a * u[k - 1] + e[k]
    psi = np.interp(t - lag_s, t, chi) + 0.3
    w_z = np.gradient(psi, dt) + math.radians(0.2) + rng.normal(0.0, 0.01, t.size)
    f = slice(None, None, 20)
    c, s = np.cos(chi[f]), np.sin(chi[f])
    vel = 1.3 * np.column_stack([c, s]) + u[f, None] * np.column_stack([-s, c])
    return t, w_z, t[f], vel + rng.normal(0, 0.02, vel.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_carried_sensors_lead_and_sway_are_read_from_the_log(seed):
    """The sideways constraint of a carried sensor (:func:`pfnav.sensors.noise.sway_sigma`)
    against a walk whose hand lags the course by 0.45 s and sways sideways by 0.25 m/s over
    0.8 s: the lag comes back as the constraint point's lever (−L·speed), and the white
    sigma at 10 Hz as the sway's low-frequency density over the update interval,
    √(2σ²τ/Δt) (four minutes of a 0.8 s process give its variance to about 10 %; the
    line taken out of each run takes a little: within 20 %)."""
    from pfnav.sensors.noise import sway_sigma

    t, w_z, tf, vel = _carried_walk(0.45, 0.25, 0.8, seed)
    sigma, lever_x, info = sway_sigma(t, w_z, tf, vel, np.ones(tf.size, bool), 0.1)
    assert info["turn_slope_s"] == pytest.approx(0.45, rel=0.15)
    assert lever_x == pytest.approx(-0.45 * 1.3, rel=0.15)
    want = math.sqrt(2 * 0.25**2 * 0.8 / 0.1)
    assert sigma == pytest.approx(want, rel=0.2), info


def test_a_sensor_held_on_the_path_reads_no_lead_and_little_sway():
    """A hand that holds the sensor on the path (no lag, 2 cm/s of sway): the lever is near 0
    and the sigma at 10 Hz far below the 0.5 m/s the carried-sensor constraint keeps as its
    floor (the pipeline takes the larger); too short a track says so."""
    from pfnav.sensors.noise import sway_sigma

    t, w_z, tf, vel = _carried_walk(0.0, 0.02, 0.8, 3)
    sigma, lever_x, info = sway_sigma(t, w_z, tf, vel, np.ones(tf.size, bool), 0.1)
    assert abs(lever_x) < 0.05
    assert sigma < 0.2
    short = tf < 20.0
    sigma, lever_x, info = sway_sigma(t, w_z, tf, vel, short, 0.1)
    assert math.isnan(sigma) and math.isnan(lever_x) and "under" in info["method"]
