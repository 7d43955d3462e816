"""Seeded simulation of a 1-D land-vehicle drive with an MTi-G-like accelerometer and GPS.

The trajectory is a sum of smooth acceleration pulses ``A·sin²(π·s/T)`` (continuous jerk),
integrated in closed form, so the truth carries no discretisation error of its own: a standing
start, an acceleration to the cruise speed, gentle speed changes, braking and a stop.

Sensor model (the defaults of :class:`SimulationConfig`)::

    γ = (1 + S0 + S_gm(t))·a + b0 + b_gm(t) + η       η ~ N(0, n_a²·f_imu)
    z = d(t_g) + e_gm(t_g) + u                          u ~ N(0, σ_w²)

with turn-on values ``b0 ~ U(±0.1) m/s²``, ``S0 ~ U(±3 %)`` and Gauss–Markov parts; with
``gnss_outlier_prob`` > 0 a fix is, with that probability, off by a further N(0, σ_o²).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pfnav.config import SimulationConfig
from pfnav.sensors.gauss_markov import simulate_gauss_markov


@dataclass
class Pulse:
    """One acceleration pulse: start (s), duration (s), peak (m/s²)."""

    t0: float
    dur: float
    peak: float

    @property
    def dv(self) -> float:
        return 0.5 * self.peak * self.dur


@dataclass
class SimulatedDrive:
    """A simulated drive: sensor data and truth, SI units, time in seconds.

    ``truth`` has columns t, d, v, a, b, S at the IMU times; ``gnss_truth_d`` is the true
    position at each GNSS epoch.
    """

    imu_t: np.ndarray
    acc_x: np.ndarray
    gnss_t: np.ndarray
    gnss_d: np.ndarray
    gnss_truth_d: np.ndarray
    truth: dict[str, np.ndarray]
    config: SimulationConfig
    seed: int


def speed_profile(cfg: SimulationConfig, rng: np.random.Generator) -> list[Pulse]:
    """Random acceleration pulses for a drive of ``cfg.duration_s`` seconds."""
    dur = cfg.duration_s
    # phases scale with the duration; the default 150 s drive is the reference
    f = dur / 150.0
    t = rng.uniform(3.0, 8.0) * f
    pulses: list[Pulse] = []
    v_cruise = rng.uniform(0.8, 1.0) * cfg.max_speed_mps
    f_acc = f * cfg.accel_time_scale
    t_acc = rng.uniform(9.0, 14.0) * f_acc
    pulses.append(Pulse(t, t_acc, 2.0 * v_cruise / t_acc))
    t += t_acc
    v = v_cruise
    t_brake = rng.uniform(7.0, 11.0) * f_acc
    t_stop_margin = rng.uniform(6.0, 12.0) * f
    brake_start = dur - t_stop_margin - t_brake
    while True:
        gap = rng.uniform(4.0, 12.0) * f
        t_p = rng.uniform(5.0, 12.0) * f_acc
        if t + gap + t_p > brake_start - 2.0 * f:
            break
        lo = max(-3.0, 0.35 * cfg.max_speed_mps - v)
        hi = min(3.0, cfg.max_speed_mps - v)
        dv = rng.uniform(lo, hi)
        pulses.append(Pulse(t + gap, t_p, 2.0 * dv / t_p))
        t += gap + t_p
        v += dv
    pulses.append(Pulse(brake_start, t_brake, -2.0 * v / t_brake))
    return pulses


def kinematics(pulses: list[Pulse], t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form position (m), velocity (m/s) and acceleration (m/s²) at times ``t``."""
    d = np.zeros_like(t)
    v = np.zeros_like(t)
    a = np.zeros_like(t)
    for p in pulses:
        s = np.clip(t - p.t0, 0.0, p.dur)
        w = 2.0 * math.pi / p.dur
        a += np.where((t > p.t0) & (t < p.t0 + p.dur), p.peak * np.sin(0.5 * w * s) ** 2, 0.0)
        v += 0.5 * p.peak * (s - np.sin(w * s) / w)
        d += 0.5 * p.peak * (0.5 * s * s + (np.cos(w * s) - 1.0) / (w * w))
        d += p.dv * np.maximum(t - p.t0 - p.dur, 0.0)
    return d, v, a


def simulate(cfg: SimulationConfig | None = None, seed: int = 1) -> SimulatedDrive:
    """Simulate a drive. Deterministic for a given configuration and seed."""
    cfg = cfg or SimulationConfig()
    ss = np.random.SeedSequence(seed)
    r_traj, r_imu, r_gnss = (np.random.default_rng(c) for c in ss.spawn(3))
    pulses = speed_profile(cfg, r_traj)

    n_imu = int(math.floor(cfg.duration_s * cfg.imu_rate_hz)) + 1
    imu_t = np.arange(n_imu) / cfg.imu_rate_hz
    d, v, a = kinematics(pulses, imu_t)
    b = r_imu.uniform(-cfg.bias_turn_on, cfg.bias_turn_on) + simulate_gauss_markov(
        imu_t, cfg.bias_sigma, cfg.bias_tau_s, r_imu
    )
    s = r_imu.uniform(-cfg.scale_turn_on, cfg.scale_turn_on) + simulate_gauss_markov(
        imu_t, cfg.scale_sigma, cfg.scale_tau_s, r_imu
    )
    sigma_acc = cfg.acc_noise_density * math.sqrt(cfg.imu_rate_hz)
    acc_x = (1.0 + s) * a + b + sigma_acc * r_imu.standard_normal(n_imu)

    gnss_t = np.arange(cfg.gnss_offset_s, cfg.duration_s, 1.0 / cfg.gnss_rate_hz)
    g_d, _, _ = kinematics(pulses, gnss_t)
    err = gnss_errors(cfg, gnss_t, r_gnss)
    truth = {"t": imu_t, "d": d, "v": v, "a": a, "b": b, "S": s}
    return SimulatedDrive(imu_t, acc_x, gnss_t, g_d + err, g_d, truth, cfg, seed)


def gnss_errors(cfg: SimulationConfig, gnss_t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The simulated receiver's error [m] at the fix times ``gnss_t`` [s]: the Gauss–Markov
    wander, white noise, and with ``gnss_outlier_prob`` the mixture's outliers, drawn from
    ``rng`` in that order (the reference process of :mod:`pfnav.evaluate.bound` draws the same)."""
    err = simulate_gauss_markov(gnss_t, cfg.gnss_gm_sigma_m, cfg.gnss_gm_tau_s, rng)
    err += cfg.gnss_white_sigma_m * rng.standard_normal(gnss_t.size)
    if cfg.gnss_outlier_prob > 0.0:
        outlier = rng.random(gnss_t.size) < cfg.gnss_outlier_prob
        err += outlier * cfg.gnss_outlier_sigma_m * rng.standard_normal(gnss_t.size)
    return err
