"""The 3-D simulator builds its fine grid a chunk at a time (#25: its memory): the same
drive to the last digit whatever the chunk, and the position the same as SciPy's
cumulative Simpson integral over the whole grid."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

from pfnav.config import ImuConfig, Simulation3DConfig
from pfnav.sim import drive3d
from pfnav.sim.drive3d import (
    OVERSAMPLE,
    DriveOptions,
    _fine_motion,
    _geodetic_path,
    _Integral,
    simulate_drive_3d,
    walking_config,
)


def test_the_piecewise_simpson_integral_is_scipys():
    """Random uneven grids cut at random even points: the running integral equals
    ``cumulative_simpson(y, x=x, initial=0)`` to the last digit."""
    rng = np.random.default_rng(0)
    for n in (3, 4, 11, 200, 201):
        x = np.cumsum(rng.uniform(0.1, 1.0, n))
        y = rng.standard_normal(n)
        whole = 2.5 + cumulative_simpson(y, x=x, initial=0.0)
        # even cut points, each piece two intervals or more (as the simulator's: whole IMU
        # intervals of ten fine ones)
        inner = sorted({int(c) for c in 2 * rng.integers(1, max(2, n // 2), 3)})
        cuts = [0]
        for c in inner:
            if c - cuts[-1] >= 2 and n - 1 - c >= 2:
                cuts.append(c)
        cuts.append(n - 1)
        acc = _Integral(2.5, n)
        got = np.empty(n)
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            q = min(b + 2, n - 1)
            vals = acc.values(y[a : q + 1], x[a : q + 1], a)
            got[a : b + 1] = vals[: b - a + 1]
            acc.commit(y[a : q + 1], x[a : q + 1], a, b)
        np.testing.assert_array_equal(got, whole)


@pytest.mark.parametrize(
    ("cfg", "opts"),
    [
        (walking_config(duration_s=65.0), None),
        (Simulation3DConfig(duration_s=70.0), DriveOptions(speed_bumps=3, vibration_acc=0.2)),
    ],
)
def test_a_drive_does_not_depend_on_its_chunks(monkeypatch, cfg, opts):
    """Seven IMU intervals a chunk, or the whole drive in one: the same samples, fixes and
    truth; and the truth's position is SciPy's integral over the whole fine grid."""
    monkeypatch.setattr(drive3d, "CHUNK_IMU", 10**9)
    one = simulate_drive_3d(cfg, 3, opts)
    monkeypatch.setattr(drive3d, "CHUNK_IMU", 7)
    cut = simulate_drive_3d(cfg, 3, opts)
    for name in ("imu_t", "w_imu", "f_imu", "gnss_t", "gnss_llh", "gnss_vel_ned"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(one, name), err_msg=name)
    for name in one.truth:
        np.testing.assert_array_equal(cut.truth[name], one.truth[name], err_msg=name)
    # the oracle: the whole fine grid at once, integrated by SciPy
    rng = np.random.default_rng(3)
    o = opts or DriveOptions()
    plans = drive3d.drive_plan(cfg, rng)
    psi0 = rng.uniform(-np.pi, np.pi)
    n_fine = (one.imu_t.size - 1) * OVERSAMPLE + 1
    tf = np.arange(n_fine) * (1.0 / cfg.imu_rate_hz / OVERSAMPLE)
    v_ref = None
    if cfg.step_hz > 0:
        v = np.maximum(drive3d._pulse_sums(tf, plans[0])[2] + o.start_speed_mps, 0.0)
        v_ref = max(float(v.max()), 0.1)
    bumps = []
    if o.speed_bumps:
        v = np.maximum(drive3d._pulse_sums(tf, plans[0])[2] + o.start_speed_mps, 0.0)
        fast = np.flatnonzero(v >= 3.0)
        ks = np.sort(rng.choice(fast, size=o.speed_bumps, replace=False))
        bumps = [(float(tf[k]), float(v[k])) for k in ks]
    _, vel, _, _, _ = _fine_motion(cfg, o, plans, psi0, v_ref, bumps, tf)
    lat, lon, h, _, _ = _geodetic_path(cfg, tf, vel)
    llh = np.stack([lat, lon, h], axis=1)[::OVERSAMPLE]
    np.testing.assert_array_equal(one.truth["llh"], llh)


@pytest.mark.parametrize(
    ("cfg", "opts"),
    [
        (walking_config(duration_s=60.0), None),
        (
            Simulation3DConfig(duration_s=60.0, imu_rate_hz=200.0, mount_rpy_deg=(1.0, -2.0, 3.0)),
            DriveOptions(speed_bumps=2, vibration_acc=0.2, vibration_gyro_dps=0.1),
        ),
    ],
)
def test_the_streamed_files_are_the_whole_drives(monkeypatch, tmp_path, cfg, opts):
    """``pfnav simulate``'s files written a chunk at a time (the IMU's errors drawn chunk by
    chunk, each whole-log draw continued) are the files of the drive simulated whole, byte
    for byte — with 13 IMU samples a chunk and with one chunk for the whole drive."""
    from pfnav.sim.drive3d import stream_drive_3d, write_drive_3d

    monkeypatch.setattr(drive3d, "CHUNK_IMU", 10**9)
    write_drive_3d(simulate_drive_3d(cfg, 5, opts), tmp_path / "whole")
    monkeypatch.setattr(drive3d, "CHUNK_IMU", 13)
    stream_drive_3d(cfg, 5, tmp_path / "stream", opts)
    for name in ("imu.csv", "gnss.pos", "truth.pos", "config.toml"):
        a, b = (tmp_path / d / name for d in ("whole", "stream"))
        assert a.read_bytes() == b.read_bytes(), name


def test_a_drive_with_clock_errors_keeps_its_truth_on_the_truths_clock(tmp_path):
    """A drive given an IMU clock offset (``with_clock_errors``) has its IMU's stamps moved,
    not the truth's: truth.pos is written on the truth's own times (a review found the
    writer had stamped it with the IMU's, 80 ms early, and the clock tests scored against
    it), imu.csv on the IMU's."""
    from pfnav.io.fixes import read_fixes
    from pfnav.io.imu_logs import read_imu_log
    from pfnav.sim.drive3d import with_clock_errors, write_drive_3d

    cfg = walking_config(duration_s=60.0)
    d = with_clock_errors(simulate_drive_3d(cfg, 2), imu_offset_s=0.08)
    write_drive_3d(d, tmp_path)
    step = int(round(cfg.imu_rate_hz / 10.0))
    truth = read_fixes(tmp_path / "truth.pos", "auto")
    np.testing.assert_allclose(truth.t - cfg.start_gpst_s, d.truth["t"][::step], atol=6e-4)
    imu, _ = read_imu_log(tmp_path / "imu.csv", ImuConfig(format="generic-csv"))
    np.testing.assert_allclose(imu.t - cfg.start_gpst_s, d.imu_t, atol=1e-6)
    assert abs(float(np.median(d.imu_t - d.truth["t"])) + 0.08) < 1e-9
