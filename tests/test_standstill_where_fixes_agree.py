"""A standstill only where the fixes agree: a good IMU on a smooth, straight, level cruise is
as quiet as one standing still, and a start there must level in motion, not on the cruise.
Reference: the simulator's truth (a level road, no body roll or pitch: the platform is level
throughout, and its speed is known)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from cli_inprocess import pfnav_inprocess

from pfnav.config import Simulation3DConfig, load_config
from pfnav.nav.frames import static_mask
from pfnav.pipeline.start_strapdown import detect_static, fix_velocities, read_logs_3d
from pfnav.sim.drive3d import simulate_drive_3d, write_drive_3d

# level roads and a body that neither rolls nor pitches: the truth's tilt is 0 throughout
LEVEL = {"max_grade_deg": 0.0, "roll_per_lateral_acc_deg": 0.0, "pitch_per_acc_deg": 0.0}
LEVER = [0.3, 0.0, -1.0]  # the simulator's default arm, given to the run as a user would


@pytest.fixture(scope="module")
def cruise(tmp_path_factory):
    """A simulated drive written with positions only (no velocities: the speed is the
    smoothed track's), and the first IMU time [s from its first sample] at which the IMU
    is quiet while the car moves faster than 3 m/s, for 3 s or more."""
    d = simulate_drive_3d(Simulation3DConfig(duration_s=150.0, **LEVEL), 1)
    out = tmp_path_factory.mktemp("cruise")
    write_drive_3d(d, out, velocities=False)
    quiet = static_mask(d.imu_t, d.f_imu, d.w_imu, 1.0, 0.05, math.radians(1.5))
    speed = np.interp(d.imu_t, d.gnss_t, np.hypot(d.gnss_vel_ned[:, 0], d.gnss_vel_ned[:, 1]))
    cruising = quiet & (speed > 3.0)
    n = int(3.0 / float(np.median(np.diff(d.imu_t))))
    runs = np.convolve(cruising.astype(float), np.ones(n), "valid") >= n - 0.5
    assert runs.any(), "the simulated drive has no quiet cruise: the test would prove nothing"
    k = int(np.argmax(runs))
    return out, float(d.imu_t[k] - d.imu_t[0]), d, cruising


def test_a_quiet_imu_on_moving_fixes_is_not_standing(cruise):
    out, _, d, cruising = cruise
    cfg = load_config(None, {"strapdown.lever_arm_frd_m": LEVER})
    t, w, f, fixes, _ = read_logs_3d(cfg, out / "imu.csv", out / "gnss.pos")
    speed, vel_sd, _ = fix_velocities(cfg, fixes)
    imu_only = detect_static(t, w, f, cfg.strapdown)
    agreed = detect_static(t, w, f, cfg.strapdown, fixes, speed, vel_sd)
    true_speed = np.interp(t, d.gnss_t - d.imu_t[0], np.hypot(*d.gnss_vel_ned[:, :2].T))
    # the IMU alone takes a good share of the cruise for a standstill (the test can fail)
    assert (imu_only & (true_speed > 2.0)).mean() > 0.05
    # with the fixes, no sample faster than a slow walk is called standing
    assert not (agreed & (true_speed > 1.0)).any()
    # and the real standstills stay: the start's and the stop's
    assert (agreed & (true_speed < 0.05)).sum() >= 0.9 * (imu_only & (true_speed < 0.05)).sum()


def test_a_start_on_a_quiet_cruise_levels_in_motion(cruise, tmp_path):
    out, t_cut, _, _ = cruise
    cfg = tmp_path / "lever.toml"
    cfg.write_text(f"[strapdown]\nlever_arm_frd_m = {LEVER}\n")
    r = pfnav_inprocess(
        *["run", "--model", "strapdown", "--config", cfg],
        *["--imu", out / "imu.csv", "--gnss", out / "gnss.pos"],
        *["--truth", out / "truth.pos", "--from", f"{t_cut:.2f}", "--quiet"],
        *["--no-figures", "--out", tmp_path / "run"],
    )
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    a = s["alignment"]
    assert a["method"].startswith("in motion"), a["method"]
    assert a["static_for_alignment"] is None
    # the platform is level: the motion supports no more than a degree of tilt
    roll, pitch, _ = a["initial_rpy_deg"]
    assert abs(roll) < 1.0 and abs(pitch) < 1.0, a["initial_rpy_deg"]
