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
