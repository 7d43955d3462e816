"""Strapdown mechanization: the Earth model against published values, quaternions, and the
navigator against truth trajectories built independently of it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pfnav.config import Simulation3DConfig
from pfnav.nav.earth import (
    OMEGA_IE,
    gravity_ned,
    gravity_ned_array,
    radii,
    radii_array,
    transport_rate_ned,
)
from pfnav.nav.mechanization import (
    dcm_from_q_array,
    euler_from_q_array,
    navigate,
    q_from_euler,
    q_from_euler_array,
    q_to_dcm,
)
from pfnav.sim.drive3d import simulate_drive_3d, walking_config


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


def test_earth_model_against_wgs84_values():
    # WGS-84 (NIMA TR8350.2): normal gravity 9.7803253359 at the equator, 9.8321849378 at
    # the poles; radii of curvature at the equator a(1-e²) and a
    assert abs(gravity_ned(0.0, 0.0)[2] - 9.7803253359) < 1e-9
    assert abs(gravity_ned(math.pi / 2, 0.0)[2] - 9.8321849378) < 1e-7
    r_n, r_e = radii(0.0)
    assert abs(r_n - 6335439.327) < 1e-3 and abs(r_e - 6378137.0) < 1e-6
    # free-air gradient near the surface: about -3.086e-6 m/s² per metre
    grad = (gravity_ned(0.7, 1000.0)[2] - gravity_ned(0.7, 0.0)[2]) / 1000.0
    assert abs(grad + 3.086e-6) < 0.01e-6
    lat = np.array([0.1, 0.7, -1.2])
    np.testing.assert_allclose(
        gravity_ned_array(lat, 250.0), [gravity_ned(x, 250.0) for x in lat], rtol=1e-14
    )


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-3.1, 3.1),
    st.floats(-1.5, 1.5),
    st.floats(-3.1, 3.1),
)
def test_quaternion_euler_round_trip(roll, pitch, yaw):
    q = q_from_euler(roll, pitch, yaw)
    np.testing.assert_allclose(q_from_euler_array([roll, pitch, yaw]), q, atol=1e-14)
    np.testing.assert_allclose(euler_from_q_array(q), [roll, pitch, yaw], atol=1e-9)
    c = q_to_dcm(q)
    np.testing.assert_allclose(c @ c.T, np.eye(3), atol=1e-12)
    # the z-y-x DCM written out independently
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    np.testing.assert_allclose(c, rz @ ry @ rx, atol=1e-12)
    np.testing.assert_allclose(dcm_from_q_array(q[None])[0], c, atol=1e-14)


def _stationary_imu(lat, h, rpy, dt, n):
    """What a perfect IMU at rest on the rotating Earth reads: f = −C_bn g, ω = C_bn ω_ie."""
    c_nb = q_to_dcm(q_from_euler(*rpy))
    g = np.array(gravity_ned(lat, h))
    w_ie = OMEGA_IE * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    t = np.arange(n) * dt
    return t, np.tile(c_nb.T @ w_ie, (n, 1)), np.tile(-c_nb.T @ g, (n, 1)), c_nb


def test_standing_still_drifts_as_the_sensor_errors_imply():
    lat, h = math.radians(40.0), 1600.0
    rpy = (0.02, -0.03, 1.0)
    t, w, f, c_nb = _stationary_imu(lat, h, rpy, 0.01, 6001)  # 60 s at 100 Hz
    llh0 = np.array([lat, -1.8, h])
    q0 = q_from_euler(*rpy)
    # perfect sensors: no drift at all
    _, v, p = navigate(t, w, f, q0, np.zeros(3), llh0)
    assert np.abs(_ned_error_m(p, np.tile(llh0, (t.size, 1)))).max() < 1e-4
    assert np.abs(v).max() < 1e-5
    # a north accelerometer bias b: δv = b t, δp = ½ b t² (Schuler's 84 min period is far off)
    b = 0.01
    f_b = f + c_nb.T @ np.array([b, 0.0, 0.0])
    _, v, p = navigate(t, w, f_b, q0, np.zeros(3), llh0)
    err = _ned_error_m(p, np.tile(llh0, (t.size, 1)))
    assert abs(v[-1, 0] - b * 60.0) < 0.01 * b * 60.0
    assert abs(err[-1, 0] - 0.5 * b * 60.0**2) < 0.01 * 0.5 * b * 60.0**2
    # a gyro bias about north tilts the platform: δv̇ = −(f^n ×) δψ, so with f^n = −g·down,
    # δv_E = ½ g b t² and δp_E = g b t³/6
    bg = math.radians(0.01)
    w_b = w + c_nb.T @ np.array([bg, 0.0, 0.0])
    _, v, p = navigate(t, w_b, f, q0, np.zeros(3), llh0)
    err = _ned_error_m(p, np.tile(llh0, (t.size, 1)))
    g = gravity_ned(lat, h)[2]
    assert abs(v[-1, 1] - 0.5 * g * bg * 60.0**2) < 0.02 * 0.5 * g * bg * 60.0**2
    assert abs(err[-1, 1] - g * bg * 60.0**3 / 6.0) < 0.02 * g * bg * 60.0**3 / 6.0


def test_constant_speed_circle_closes():
    # a level circle of radius 50 m at 10 m/s, built analytically: body rate r about down
    # plus the Earth's and the transport rate, specific force the centripetal acceleration
    # with the Coriolis term, minus gravity (latitude held at the centre's: 50 m is 8e-6 rad)
    speed, r = 10.0, 0.2
    dt = 0.01
    n = int(round(2 * math.pi / r / dt)) + 1
    t = np.arange(n) * dt
    t[-1] = 2 * math.pi / r  # exactly one loop
    lat, h = math.radians(40.0), 1600.0
    psi_end = r * t  # heading at each sample's end; a sample is the mean over its interval
    psi_mid = r * (t - 0.5 * np.diff(t, prepend=0.0))
    g = np.array(gravity_ned(lat, h))
    w_ie = OMEGA_IE * np.array([math.cos(lat), 0.0, -math.sin(lat)])
    w = np.empty((n, 3))
    f = np.empty((n, 3))
    for k, psi in enumerate(psi_mid):
        c_nb = q_to_dcm(q_from_euler(0.0, 0.0, psi))
        vel = speed * np.array([math.cos(psi), math.sin(psi), 0.0])
        acc = speed * r * np.array([-math.sin(psi), math.cos(psi), 0.0])
        w_en = np.array(transport_rate_ned(lat, h, vel[0], vel[1]))
        w[k] = np.array([0.0, 0.0, r]) + c_nb.T @ (w_ie + w_en)
        f[k] = c_nb.T @ (acc + np.cross(2 * w_ie + w_en, vel) - g)
    llh0 = np.array([lat, -1.8, h])
    q, v, p = navigate(t, w, f, q_from_euler(0.0, 0.0, 0.0), np.array([speed, 0.0, 0.0]), llh0)
    err = _ned_error_m(p[-1:], llh0[None])[0]
    assert np.hypot(err[0], err[1]) < 0.02  # 314 m of circle closes to 2 cm
    assert abs(err[2]) < 0.01
    np.testing.assert_allclose(v[-1], [speed, 0.0, 0.0], atol=2e-3)
    heading = euler_from_q_array(q[-1])[2]
    assert abs(math.remainder(heading - psi_end[-1], 2 * math.pi)) < 1e-5


ERROR_FREE = {
    "acc_noise_density": 0.0,
    "acc_bias_turn_on": 0.0,
    "acc_bias_sigma": 0.0,
    "gyro_noise_density_dps": 0.0,
    "gyro_bias_sigma_dps": 0.0,
    "gyro_bias_turn_on_dps": 0.0,
    "mount_rpy_deg": [0.0, 0.0, 0.0],
}


@pytest.mark.parametrize("platform", ["vehicle", "walker"])
def test_simulated_3d_drive_is_reproduced_by_the_mechanization(platform):
    # the simulator builds its IMU from the trajectory (inverse mechanization); error-free
    # sensors must navigate back onto the truth over a drive with turns, hills and stops, and
    # over a walk with tight turns, stops and steps (bob, surge, sway)
    if platform == "vehicle":
        cfg = Simulation3DConfig(**ERROR_FREE)
    else:
        cfg = walking_config(**ERROR_FREE)
    d = simulate_drive_3d(cfg, seed=3)
    tr = d.truth
    assert np.ptp(np.unwrap(tr["rpy"][:, 2])) > math.radians(90)  # it turns
    if platform == "vehicle":
        assert np.abs(tr["rpy"][:, 1]).max() > math.radians(2)  # it climbs
    else:  # it steps: the vertical velocity bobs by A/ω = 1.5/(2π·1.9) ≈ 0.13 m/s
        assert 0.08 < np.abs(tr["vel_ned"][:, 2]).max() < 0.2
    assert (tr["speed"] < 1e-6).sum() > 5 * cfg.imu_rate_hz  # it stops
    q, v, p = navigate(d.imu_t, d.w_imu, d.f_imu, tr["q_nb"][0], tr["vel_ned"][0], tr["llh"][0])
    err = _ned_error_m(p, tr["llh"])
    assert np.abs(err[:, :2]).max() < 0.02  # 2 cm over ~1.8 km (the walk: 150 m)
    if platform == "vehicle":
        assert np.abs(err[:, 2]).max() < 0.02
        assert np.abs(v - tr["vel_ned"]).max() < 1e-3
    else:
        # a sensor swaying 3° at the step rate under gravity: the 100 Hz velocity update's
        # second-order remainder rectifies to 1.2 mm/s vertically (quadratic in the sway:
        # 0.13 mm/s at 1°), 0.10 m of height in 180 s; the horizontal stays at mm
        assert np.abs(err[:, 2]).max() < 0.2
        assert np.abs(v - tr["vel_ned"]).max() < 2e-3
    att = euler_from_q_array(q) - tr["rpy"]
    att[:, 2] = np.remainder(att[:, 2] + math.pi, 2 * math.pi) - math.pi
    assert np.abs(att).max() < 1e-6


def test_simulated_sensor_errors_have_their_configured_size():
    cfg = Simulation3DConfig(duration_s=120.0)
    d = simulate_drive_3d(cfg, seed=5)
    clean = simulate_drive_3d(
        cfg.model_copy(
            update=dict(
                acc_noise_density=0.0,
                acc_bias_turn_on=0.0,
                acc_bias_sigma=0.0,
                gyro_noise_density_dps=0.0,
                gyro_bias_sigma_dps=0.0,
                gyro_bias_turn_on_dps=0.0,
            )
        ),
        seed=5,
    )
    # same seed, same trajectory: the difference is the sensor error
    np.testing.assert_allclose(d.truth["llh"], clean.truth["llh"])
    gyro_noise = d.w_imu - clean.w_imu - d.truth["bias_gyro"]
    want = math.radians(cfg.gyro_noise_density_dps) * math.sqrt(cfg.imu_rate_hz)
    assert abs(gyro_noise.std() / want - 1.0) < 0.02  # 36 000 samples: SE 0.4 %
    acc_noise = d.f_imu - clean.f_imu - d.truth["bias_acc"]
    assert abs(acc_noise.std() / (cfg.acc_noise_density * 10.0) - 1.0) < 0.02
    # GNSS error: antenna truth against the fixes, about √(0.5² + 2²) m per horizontal axis
    e = _ned_error_m(d.gnss_llh, d.truth["gnss_llh"])
    assert 1.0 < e[:, :2].std() < 3.5
    assert abs(np.hypot(cfg.gnss_white_sigma_m, cfg.gnss_gm_sigma_m) - d.gnss_std_ned[0, 0]) < 1e-12
