"""Frames against published geodetic points; the along-track reduction on a synthetic track
and on the shared drive."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from conftest import require_data

from pfnav.config import GnssConfig, ImuConfig
from pfnav.io.records import GnssFixes, ImuSamples
from pfnav.nav.frames import axis_map, geodetic_to_enu, roll_pitch_from_gravity, rotation_rpy
from pfnav.nav.reduction import along_track, degrade, forward_specific_force
from pfnav.units import G0


def test_geodetic_conversions_against_published_points():
    # the WGS-84 ellipsoid: equator/prime meridian at a = 6378137 m; the pole at b
    x, y, z = pymap3d.geodetic2ecef(0.0, 0.0, 0.0)
    assert (x, y, z) == pytest.approx((6378137.0, 0.0, 0.0), abs=1e-6)
    x, y, z = pymap3d.geodetic2ecef(90.0, 0.0, 0.0)
    assert z == pytest.approx(6356752.314245, abs=1e-5)
    # one arc-second of latitude at 45° is ~30.87 m north
    enu = geodetic_to_enu(
        np.array([45.0 + 1 / 3600]), np.array([7.0]), np.array([0.0]), (45.0, 7.0, 0.0)
    )
    assert enu[0, 1] == pytest.approx(30.87, abs=0.01) and abs(enu[0, 0]) < 1e-6


def test_axis_map_and_rotations():
    m = axis_map("-x,+y,-z")
    np.testing.assert_array_equal(m @ np.array([1.0, 2.0, 3.0]), [-1.0, 2.0, -3.0])
    with pytest.raises(ValueError):
        axis_map("x,x,z")
    r = rotation_rpy(10.0, -20.0, 30.0)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    # an IMU pitched by θ in a level vehicle reads (g sin θ, 0, −g cos θ) at rest
    th = -6.8
    f_imu = rotation_rpy(0, th, 0).T @ np.array([0.0, 0.0, -G0])
    assert roll_pitch_from_gravity(f_imu[None, :])[1] == pytest.approx(th)


def _circle_fixes(noise: float, with_velocity: bool) -> tuple[GnssFixes, float]:
    rng = np.random.default_rng(0)
    t = np.arange(0, 120, 0.25)
    r, w = 50.0, 0.1  # 5 m/s on a 50 m circle
    e, n = r * np.sin(w * t), r * (1 - np.cos(w * t))
    lat, lon, h = pymap3d.enu2geodetic(
        e + noise * rng.standard_normal(t.size),
        n + noise * rng.standard_normal(t.size),
        0 * t,
        40.0,
        -105.0,
        1600.0,
    )
    vel = np.stack([r * w * np.cos(w * t), r * w * np.sin(w * t), 0 * t], axis=1)
    fx = GnssFixes(t, lat, lon, h, np.ones(t.size, int), vel_enu_mps=vel if with_velocity else None)
    return fx, r * w * (t[-1] - t[0])


def test_along_track_from_velocities_and_from_a_noisy_track():
    fx, length = _circle_fixes(0.0, True)
    tr = along_track(fx, GnssConfig())
    assert tr.d[-1] == pytest.approx(length, rel=1e-4)
    fx, length = _circle_fixes(2.0, False)
    raw = np.sum(
        np.linalg.norm(
            np.diff(
                geodetic_to_enu(fx.lat_deg, fx.lon_deg, fx.h_m, (40.0, -105.0, 1600.0)), axis=0
            ),
            axis=1,
        )
    )
    tr = along_track(fx, GnssConfig(smoothing_s=3.0))
    # the raw arc length of 2 m noise at 4 Hz is several times too long; the smoothed is close
    assert raw > 2 * length
    assert tr.d[-1] == pytest.approx(length, rel=0.1)


def test_degrade_is_seeded_and_has_its_sigma():
    t = np.arange(0, 2000, 0.25)
    d = np.zeros(t.size)
    a = degrade(d, t, 2.0, 0.0, 5)
    assert np.array_equal(a, degrade(d, t, 2.0, 0.0, 5))
    assert np.std(a) == pytest.approx(2.0, rel=0.03)
    g = degrade(d, t, 2.0, 30.0, 5)
    assert np.corrcoef(g[:-4], g[4:])[0, 1] == pytest.approx(np.exp(-1 / 30), abs=0.02)


@pytest.mark.parametrize(
    "mount", [(1.0, -6.8, 5.0), (180.0, 0.0, -90.0), (0.0, 3.0, 90.0), (-170.0, 10.0, 135.0)]
)
@pytest.mark.parametrize("t_start", [0.0, 21.0], ids=["standing", "moving"])
def test_mount_found_in_motion_at_any_orientation(mount, t_start):
    """A synthetic IMU mounted at any orientation (upside down, turned 90°...), on a drive
    that accelerates, turns and brakes: the mount is found from the motion alone, whether the
    log starts standing or already moving, and the forward specific force is the truth."""
    t = np.arange(0, 60, 0.01)

    def pulse(t0, dur):  # smooth in jerk, as a car drives
        s = np.clip((t - t0) / dur, 0, 1)
        return np.sin(np.pi * s) ** 2

    acc = 1.5 * pulse(5, 10) - 1.5 * pulse(40, 10) + 0.3
    speed = 2.0 + np.concatenate([[0], np.cumsum(0.5 * (acc[1:] + acc[:-1]) * 0.01)])
    lat_acc = 2.0 * pulse(22, 6) - 1.5 * pulse(31, 5)  # turns while accelerating
    rate = lat_acc / speed  # the course turns at the centripetal acceleration over speed
    course = np.concatenate([[0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * 0.01)])
    f_vehicle = np.stack([acc, lat_acc, -G0 * np.ones_like(t)], axis=1)
    r = rotation_rpy(*mount)
    f_imu = f_vehicle @ r  # (Rᵀ f)ᵀ: the IMU's reading
    k = t >= t_start
    imu = ImuSamples(t[k], (f_imu @ axis_map("-x,+y,-z").T)[k])  # logged on x-back, z-up
    tg = t[::25]
    vel_enu = np.stack([speed * np.sin(course), speed * np.cos(course), 0 * speed], 1)[::25]
    from pfnav.nav.reduction import AlongTrack

    track = AlongTrack(
        tg, np.zeros(tg.size), speed[::25], np.zeros((tg.size, 3)), (0, 0, 0), vel_enu
    )
    ff = forward_specific_force(imu, track, ImuConfig(axes="-x,+y,-z"))
    # the same rotation (Euler angles of an upside-down mount have two spellings)
    # (the whole rotation by Wahba's fit; the yaw again from the forward axis alone)
    for rpy in (ff.estimated["estimated_rpy_deg"], ff.mount_rpy_deg):
        assert np.degrees(np.abs(rotation_rpy(*rpy) - r).max()) < 0.5, rpy
    assert ff.estimated["sigma_yaw_deg"] < 1.0
    assert np.max(np.abs(ff.f_fwd - acc[k])) < 0.05


def test_shared_drive_reduction():
    from pfnav.io.imu_logs import read_csv_timetag
    from pfnav.io.rtklib import read_rtklib_pos

    pos = require_data("drive0708/gnss_1934_sf.pos")
    log = require_data("drive0708/imu_1934.csv")
    cfg = ImuConfig(acc_unit="g", gyro_unit="deg/s", axes="-x,+y,-z", time_offset_s=-0.11)
    imu, info = read_csv_timetag(log, cfg)
    assert len(imu) == 54860 and not imu.skipped
    fx = read_rtklib_pos(pos)
    tr = along_track(fx, GnssConfig())
    assert tr.d[-1] == pytest.approx(4050.0, rel=0.01)  # the data's README: 4.05 km
    ff = forward_specific_force(imu, tr, cfg)
    roll, pitch, yaw = ff.mount_rpy_deg
    assert pitch == pytest.approx(-6.8, abs=0.6)  # upstream's mount pitch, with road grade
    # the smoothed forward specific force follows d|v|/dt (README: correlation ~0.89)
    acc = np.gradient(tr.speed, tr.t)
    f_s = np.interp(tr.t, ff.t, np.convolve(ff.f_fwd, np.ones(25) / 25, "same"))
    inside = (tr.t > imu.t[0] + 1) & (tr.t < imu.t[-1] - 1)
    assert np.corrcoef(f_s[inside], acc[inside])[0, 1] > 0.85


def test_levelled_forward_axis_removes_a_slow_tilt():
    """A carried sensor whose pitch wanders by ±5° over seconds while the walker's forward
    acceleration is a step rhythm: the fixed forward axis reads g·sin(pitch) (up to 0.85
    m/s²); levelled against the 2 s mean specific force it reads the acceleration again."""
    from pfnav.nav.reduction import level_forward_axis

    t = np.arange(0.0, 60.0, 0.01)
    a_fwd = 0.8 * np.sin(2 * np.pi * 1.9 * t)  # steps average out within the window
    pitch = np.radians(5.0) * np.sin(2 * np.pi * t / 20.0)
    # the specific force in a frame pitched nose-up by θ: C_bn (a, 0, −g) =
    # (a cosθ + g sinθ, 0, a sinθ − g cosθ)
    f = np.stack(
        [
            a_fwd * np.cos(pitch) + G0 * np.sin(pitch),
            0 * t,
            a_fwd * np.sin(pitch) - G0 * np.cos(pitch),
        ],
        axis=1,
    )
    fixed_err = np.abs(f[:, 0] - a_fwd).max()
    levelled_err = np.abs(level_forward_axis(f, t, 2.0) - a_fwd)[200:-200].max()
    assert fixed_err > 0.8
    assert levelled_err < 0.1, levelled_err
