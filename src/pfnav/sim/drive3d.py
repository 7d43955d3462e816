"""Seeded simulation of a 3-D land-vehicle drive — turns, hills, stops — with an MTi-G-like
IMU (accelerometer and gyro) and GPS, for the strapdown filters' tests and studies.

The trajectory is built from smooth pulses ``A·sin²(π·s/T)`` in the forward acceleration, the
yaw rate and the rate of road grade, whose integrals are closed-form; the body rolls outward in
turns and pitches with the forward acceleration (suspension). Velocity and attitude are exact
functions of time; the position is their integral over the WGS-84 ellipsoid on a grid ten
times finer than the IMU's. The IMU's truth is the inverse of the mechanization:

    ω_ib^b = ω_nb^b + C_bn (ω_ie^n + ω_en^n)
    f^b    = C_bn (v̇^n + (2 ω_ie^n + ω_en^n) × v^n − g^n)

averaged over each sample interval (Simpson on the fine grid: an integrating IMU whose sample
is the mean rate over the interval ending at its time stamp, the convention of
:mod:`pfnav.nav.mechanization`). Sensor errors, per axis (the defaults of
:class:`~pfnav.config.Simulation3DConfig`)::

    f̃ = (1 + s_a) f + b_a0 + b_a,gm(t) + η_a        η_a ~ N(0, n_a²·f_imu)
    ω̃ = (1 + s_g) ω + b_g,gm(t) + η_g               η_g ~ N(0, n_g²·f_imu)

with the gyro bias a Gauss–Markov process drawn from its stationary law at turn-on ("bias
stability" σ). GPS fixes are the antenna's position (lever arm through the true attitude) plus
white and Gauss–Markov errors per NED axis, and its velocity plus white noise; the sigmas it
reports are the true ones times ``DriveOptions.gnss_sigma_factor`` (a receiver that is
optimistic, < 1, or pessimistic, > 1, about itself).

:class:`DriveOptions` adds what the configuration section does not hold: a drive that starts
cruising (``start_speed_mps``, the highway plan), speed bumps, the vehicle's vibration and
the declared-sigma factor. The sensor grades and the highway/city/walk presets built from them
are in :mod:`pfnav.sim.grades`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.integrate import cumulative_simpson

from pfnav.config import Simulation3DConfig
from pfnav.nav.earth import OMEGA_IE, gravity_ned_array, radii_array
from pfnav.nav.frames import rotation_rpy
from pfnav.nav.mechanization import dcm_from_q_array, q_from_euler_array
from pfnav.sensors.gauss_markov import _gm_recursion

OVERSAMPLE = 10  # fine-grid points per IMU interval (even, for Simpson)


@dataclass(frozen=True)
class DriveOptions:
    """What a simulated drive has beyond :class:`~pfnav.config.Simulation3DConfig` (the
    defaults reproduce the drives simulated before these options, sample for sample).

    Attributes
    ----------
    plan : ``"drive"`` (a standing start, turns, hills, stops: :func:`drive_plan`) or
        ``"highway"`` (already at ``start_speed_mps`` at the first sample, speed changes and
        gentle curves, no stop: :func:`highway_plan`)
    start_speed_mps : speed at the first sample [m/s] (the highway plan)
    speed_bumps : number of speed humps driven over (0.05 m high, 3 m long) [1]
    vibration_acc : RMS of the vehicle's vibration on each accelerometer axis at
        ``vibration_ref_speed_mps`` and above [m/s²]
    vibration_gyro_dps : the same on each gyro axis [deg/s]
    vibration_tau_s : correlation time of the vibration (first order) [s]
    vibration_idle : share of the vibration while standing (an idling engine) [1]
    vibration_ref_speed_mps : speed from which the vibration is full [m/s]
    gnss_sigma_factor : reported sigma / true sigma of the receiver's positions and
        velocities [1]
    gnss_velocity : ``"ned"`` (a Doppler velocity, three axes) or ``"speed-course"`` (a
        receiver that reports speed and course: the vertical velocity written as 0, with the
        same declared sigma as the horizontal axes)
    """

    plan: Literal["drive", "highway"] = "drive"
    start_speed_mps: float = 0.0
    speed_bumps: int = 0
    vibration_acc: float = 0.0
    vibration_gyro_dps: float = 0.0
    vibration_tau_s: float = 0.02
    vibration_idle: float = 0.3
    vibration_ref_speed_mps: float = 20.0
    gnss_sigma_factor: float = 1.0
    gnss_velocity: Literal["ned", "speed-course"] = "ned"


@dataclass
class Drive3D:
    """A simulated 3-D drive. Times in s; IMU in the IMU's own axes (FRD when the mount is
    zero); GNSS at the antenna.

    ``truth`` at the IMU times: ``t``, ``llh`` (rad, rad, m), ``vel_ned`` (m/s), ``rpy``
    (rad, vehicle FRD in NED), ``q_nb``, ``bias_acc`` (m/s²), ``bias_gyro`` (rad/s), and at the
    GNSS times ``gnss_llh`` and ``gnss_vel_ned`` (the antenna's, error-free).
    """

    imu_t: np.ndarray
    w_imu: np.ndarray
    f_imu: np.ndarray
    gnss_t: np.ndarray
    gnss_llh: np.ndarray
    gnss_vel_ned: np.ndarray
    gnss_std_ned: np.ndarray
    truth: dict[str, np.ndarray]
    config: Simulation3DConfig
    seed: int
    options: DriveOptions = field(default_factory=DriveOptions)


def _pulse_sums(t: np.ndarray, pulses: list[tuple[float, float, float]]):
    """Value, derivative and integral of a sum of sin² pulses (t0, T, A) at times ``t``
    (increasing). A pulse wholly before ``t`` adds its whole integral alone, one wholly after
    adds nothing (as exactly as the sum over every pulse gives them: the leading whole
    integrals summed as scalars in the same order), so a chunk of a long drive costs its
    own pulses, not every pulse of the drive."""
    val = np.zeros_like(t)
    der = np.zeros_like(t)
    integ = np.zeros_like(t)
    if t.size == 0:
        return val, der, integ
    lead, touched = 0.0, False  # the whole integrals before any pulse that reaches t
    for t0, dur, amp in pulses:
        if t0 >= t[-1]:
            continue  # s = 0 throughout: it adds exact zeros
        w = 2.0 * math.pi / dur
        if t[0] - t0 >= dur and t[0] >= t0 + dur:  # s = dur and outside throughout
            whole = np.array([dur])
            c = float((amp * (whole / 2.0 - np.sin(w * whole) / (2.0 * w)))[0])
            if touched:
                integ += c
            else:
                lead += c
            continue
        if not touched:
            integ += lead
            touched = True
        s = np.clip(t - t0, 0.0, dur)
        inside = (t > t0) & (t < t0 + dur)
        val += np.where(inside, amp * np.sin(math.pi * s / dur) ** 2, 0.0)
        der += np.where(inside, amp * 0.5 * w * np.sin(w * s), 0.0)
        integ += amp * (s / 2.0 - np.sin(w * s) / (2.0 * w))
    if not touched:
        integ += lead
    return val, der, integ


def drive_plan(cfg: Simulation3DConfig, rng: np.random.Generator):
    """Random pulses of forward acceleration, yaw rate and grade rate: a standing start, an
    acceleration to cruise, then turns, hills, speed changes and ``cfg.stops`` stops, and a
    final stop. Events follow each other, so a turn is driven at constant speed."""
    acc: list[tuple[float, float, float]] = []
    yaw: list[tuple[float, float, float]] = []
    grade: list[tuple[float, float, float]] = []
    t = cfg.static_s
    v = 0.0
    g = 0.0  # current grade [rad]
    g_max = math.radians(cfg.max_grade_deg)

    def change_speed(t: float, v: float, v_new: float) -> float:
        dur = max(4.0, abs(v_new - v) / 1.2)
        acc.append((t, dur, 2.0 * (v_new - v) / dur))
        return t + dur

    v_cruise = rng.uniform(0.6, 0.9) * cfg.max_speed_mps
    t = change_speed(t, v, v_cruise)
    v = v_cruise
    end_brake = cfg.duration_s - 12.0 - max(4.0, v / 1.2) - 2.0
    stops_at = sorted(rng.uniform(0.3, 0.8, cfg.stops) * cfg.duration_s)
    kinds = ["turn", "hill", "turn", "speed", "hill", "turn"]
    i = 0
    while True:
        gap = rng.uniform(2.0, 6.0)
        if stops_at and t + gap >= stops_at[0]:
            stops_at.pop(0)
            t = change_speed(t + gap, v, 0.0)
            t += rng.uniform(5.0, 10.0)
            v_new = rng.uniform(0.6, 0.9) * cfg.max_speed_mps
            t = change_speed(t, 0.0, v_new)
            v = v_new
            continue
        kind = kinds[i % len(kinds)] if i < len(kinds) else rng.choice(kinds)
        i += 1
        if kind == "turn":
            angle = rng.uniform(math.radians(30), math.radians(cfg.max_turn_deg))
            angle *= rng.choice([-1.0, 1.0])
            r_max = math.radians(cfg.max_yaw_rate_dps)
            r_peak = min(r_max, cfg.max_lateral_acc / max(v, 1.0)) * math.copysign(1.0, angle)
            dur = 2.0 * angle / r_peak
            step = (t + gap, dur, r_peak)
        elif kind == "hill":
            target = rng.uniform(-g_max, g_max) if abs(g) < 0.5 * g_max else -0.3 * g
            dur = rng.uniform(5.0, 10.0)
            step = (t + gap, dur, 2.0 * (target - g) / dur)
        else:
            v_new = rng.uniform(0.5, 1.0) * cfg.max_speed_mps
            dur = max(4.0, abs(v_new - v) / 1.2)
            step = (t + gap, dur, 2.0 * (v_new - v) / dur)
        if step[0] + step[1] > end_brake:
            break
        if kind == "turn":
            yaw.append(step)
        elif kind == "hill":
            grade.append(step)
            g += 0.5 * step[1] * step[2]
        else:
            acc.append(step)
            v += 0.5 * step[1] * step[2]
        t = step[0] + step[1]
    # level out and stop
    if abs(g) > 1e-9:
        grade.append((t + 1.0, 6.0, -2.0 * g / 6.0))
        t += 7.0
    change_speed(max(t + 1.0, end_brake), v, 0.0)
    return acc, yaw, grade


def highway_plan(cfg: Simulation3DConfig, rng: np.random.Generator, v0: float):
    """Pulses for a highway drive already at ``v0`` [m/s] at the first sample: speed changes
    of 2–5 m/s within ``[0.75, 1] × cfg.max_speed_mps``, curves of 5–30° (yaw rate capped by
    ``cfg.max_lateral_acc`` at the speed), grades within ``cfg.max_grade_deg``, 5–15 s apart;
    no standstill anywhere, the end still cruising. Returns the acceleration, yaw-rate and
    grade-rate pulses (t0 [s], T [s], amplitude) of :func:`drive_plan`."""
    acc: list[tuple[float, float, float]] = []
    yaw: list[tuple[float, float, float]] = []
    grade: list[tuple[float, float, float]] = []
    t, v, g = 0.0, v0, 0.0
    g_max = math.radians(cfg.max_grade_deg)
    v_lo, v_hi = 0.75 * cfg.max_speed_mps, cfg.max_speed_mps
    kinds = ["speed", "curve", "hill"]
    i = 0
    while True:
        gap = rng.uniform(5.0, 15.0)
        kind = kinds[i % 3] if i < 3 else rng.choice(kinds)
        i += 1
        if kind == "speed":
            dv = rng.uniform(2.0, 5.0) * rng.choice([-1.0, 1.0])
            v_new = float(np.clip(v + dv, v_lo, v_hi))
            if abs(v_new - v) < 1.0:  # at a bound: turn the change round
                v_new = float(np.clip(v - dv, v_lo, v_hi))
            dur = max(6.0, abs(v_new - v) / 0.6)  # a gentle 0.6 m/s² at most on average
            step = (t + gap, dur, 2.0 * (v_new - v) / dur)
        elif kind == "curve":
            angle = rng.uniform(math.radians(5), math.radians(30)) * rng.choice([-1.0, 1.0])
            r_peak = min(math.radians(cfg.max_yaw_rate_dps), cfg.max_lateral_acc / max(v, 1.0))
            r_peak = math.copysign(r_peak, angle)
            step = (t + gap, 2.0 * angle / r_peak, r_peak)
        else:
            target = rng.uniform(-g_max, g_max) if abs(g) < 0.5 * g_max else -0.3 * g
            dur = rng.uniform(10.0, 20.0)
            step = (t + gap, dur, 2.0 * (target - g) / dur)
        if step[0] + step[1] > cfg.duration_s - 1.0:
            break
        if kind == "speed":
            acc.append(step)
            v += 0.5 * step[1] * step[2]
        elif kind == "curve":
            yaw.append(step)
        else:
            grade.append(step)
            g += 0.5 * step[1] * step[2]
        t = step[0] + step[1]
    return acc, yaw, grade


def _bump_motion(tf: np.ndarray, bumps: list[tuple[float, float]]) -> tuple[np.ndarray, ...]:
    """Speed humps (0.05 m high, 3 m long, a sin⁴ profile) begun at times t0 [s] at speeds
    vk [m/s] (``bumps``; :func:`simulate_drive_3d` draws them where the speed is 3 m/s or
    more): the vehicle's extra up velocity [m/s] and its rate [m/s²], and the body's pitch
    following the road's slope (half of it: the wheelbase averages) [rad] and its rate
    [rad/s], on the fine grid's times ``tf``. The hump's time is its length over the speed
    at its start (the speed taken as constant over it, 0.2–1 s)."""
    up = np.zeros(tf.size)
    up_dot = np.zeros(tf.size)
    pitch = np.zeros(tf.size)
    pitch_dot = np.zeros(tf.size)
    height, length = 0.05, 3.0
    for t0, vk in bumps:
        dur = length / vk
        inside = (tf > t0) & (tf < t0 + dur)
        if not inside.any():
            continue
        # height·sin⁴(π s/T): its acceleration starts and ends at zero (a sin² hump's would
        # jump, and the IMU's interval means would carry the step into a tilt error)
        u = math.pi * (tf[inside] - t0) / dur
        k = math.pi / dur
        su, cu = np.sin(u), np.cos(u)
        z_dot = 4.0 * height * k * su**3 * cu
        z_ddot = 4.0 * height * k * k * (3.0 * su**2 * cu**2 - su**4)
        up[inside] += z_dot
        up_dot[inside] += z_ddot
        pitch[inside] += 0.5 * z_dot / vk  # nose up while climbing
        pitch_dot[inside] += 0.5 * z_ddot / vk
    return up, up_dot, pitch, pitch_dot


class _Draws:
    """One whole-log draw of standard normals (``rng.standard_normal((n, width))``, or
    ``(n,)`` with width 0) served a chunk of rows at a time: a copy of the generator keeps
    the state the draw began in and continues it (a generator's consecutive draws join up
    exactly, in C order), and ``rng`` is moved past the whole draw, a block at a time, as
    the whole draw would have moved it."""

    BLOCK = 1 << 16

    def __init__(self, rng: np.random.Generator, n: int, width: int = 0) -> None:
        self.gen = np.random.Generator(type(rng.bit_generator)())
        self.gen.bit_generator.state = rng.bit_generator.state
        self.width = width
        left = n * max(width, 1)
        while left > 0:
            k = min(left, self.BLOCK)
            rng.standard_normal(k)
            left -= k

    def take(self, rows: int) -> np.ndarray:
        return self.gen.standard_normal((rows, self.width) if self.width else rows)


class _GaussMarkov:
    """:func:`pfnav.sensors.gauss_markov.simulate_gauss_markov` over ``n`` samples, drawn as
    it draws (its start, then the n − 1 driving noises) and run a chunk of samples at a time,
    the recursion carried from chunk to chunk."""

    def __init__(self, n: int, sigma: float, tau_s: float, rng: np.random.Generator) -> None:
        self.sigma, self.tau_s = sigma, tau_s
        # the start, N(0, sigma²) (none drawn for no samples, as simulate_gauss_markov)
        self.x = rng.normal(0.0, sigma) if n > 0 else 0.0
        self.w = _Draws(rng, max(n - 1, 0))
        self.t_last: float | None = None

    def rows(self, t: np.ndarray) -> np.ndarray:
        """The process at the next samples, times ``t`` [s]."""
        first = self.t_last is None
        tt = t if first else np.concatenate([[self.t_last], t])
        w = self.w.take(tt.size - 1)
        if self.sigma == 0.0:
            out = np.full(t.size, self.x)
        else:
            out = _gm_recursion(self.x, np.diff(tt), w, self.sigma, self.tau_s)
            out = out if first else out[1:]
        self.x, self.t_last = float(out[-1]), float(t[-1])
        return out


class _ImuErrors:
    """The IMU's readings in its own axes (specific force [m/s²], rate [rad/s]) from the true
    vehicle-frame ones, a chunk of samples at a time: turn-on and Gauss–Markov biases, scale
    factors, white noise, mount. The draws are made in their whole-log order at once (each a
    :class:`_Draws` or :class:`_GaussMarkov` continued chunk by chunk)."""

    def __init__(self, cfg: Simulation3DConfig, n: int, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.acc_bias = [
            (rng.uniform(-cfg.acc_bias_turn_on, cfg.acc_bias_turn_on),
             _GaussMarkov(n, cfg.acc_bias_sigma, cfg.acc_bias_tau_s, rng))
            for _ in range(3)
        ]  # fmt: skip
        g_sigma = math.radians(cfg.gyro_bias_sigma_dps)
        g_on = math.radians(cfg.gyro_bias_turn_on_dps)
        self.gyro_bias = [
            (g_on * rng.standard_normal(), _GaussMarkov(n, g_sigma, cfg.gyro_bias_tau_s, rng))
            for _ in range(3)
        ]
        a_sig, g_sig = cfg.acc_scale_sigma, cfg.gyro_scale_sigma
        self.s_a = rng.normal(0.0, a_sig, 3) if a_sig > 0 else np.zeros(3)
        self.s_g = rng.normal(0.0, g_sig, 3) if g_sig > 0 else np.zeros(3)
        self.acc_noise, self.gyro_noise = _Draws(rng, n, 3), _Draws(rng, n, 3)
        # the IMU's axes in the vehicle frame: f_vehicle = R f_imu
        self.r_mount = rotation_rpy(*cfg.mount_rpy_deg)

    def rows(self, t: np.ndarray, f_true: np.ndarray, w_true: np.ndarray) -> tuple[np.ndarray, ...]:
        """f_imu, w_imu and the biases (vehicle frame) at the next samples (times ``t``)."""
        cfg, sq = self.cfg, math.sqrt(self.cfg.imu_rate_hz)
        b_a = np.stack([on + gm.rows(t) for on, gm in self.acc_bias], axis=1)
        b_g = np.stack([on + gm.rows(t) for on, gm in self.gyro_bias], axis=1)
        f_meas = (
            (1.0 + self.s_a) * f_true
            + b_a
            + cfg.acc_noise_density * sq * self.acc_noise.take(t.size)
        )
        w_meas = (
            (1.0 + self.s_g) * w_true
            + b_g
            + math.radians(cfg.gyro_noise_density_dps) * sq * self.gyro_noise.take(t.size)
        )
        return _rows_matmul(f_meas, self.r_mount), _rows_matmul(w_meas, self.r_mount), b_a, b_g


def _rows_matmul(x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``x @ r`` for rows of 3 as sums of elementwise products, so that a row's result does
    not depend on how many rows are multiplied at once (a BLAS kernel may block them)."""
    return x[:, 0:1] * r[0] + x[:, 1:2] * r[1] + x[:, 2:3] * r[2]


def _imu_errors(
    cfg: Simulation3DConfig,
    t: np.ndarray,
    f_true: np.ndarray,
    w_true: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, ...]:
    """:class:`_ImuErrors` over the whole of ``t`` at once: f_imu, w_imu and the biases."""
    return _ImuErrors(cfg, t.size, rng).rows(t, f_true, w_true)


class _Vibration:
    """The vehicle's vibration in the readings (specific force [m/s²], rate [rad/s]),
    a chunk of samples at a time: first-order Gauss–Markov per axis of time
    ``opts.vibration_tau_s``, its RMS growing from ``vibration_idle`` × full at rest to full
    at ``vibration_ref_speed_mps``. The motion it is of has millimetres of amplitude: it is
    put in the readings, not in the truth."""

    def __init__(self, opts: DriveOptions, n: int, rng: np.random.Generator) -> None:
        self.opts = opts
        self.gm = [
            [_GaussMarkov(n, sigma, opts.vibration_tau_s, rng) for _ in range(3)]
            for sigma in (opts.vibration_acc, math.radians(opts.vibration_gyro_dps))
        ]

    def rows(self, t: np.ndarray, speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        o = self.opts
        scale = o.vibration_idle + (1.0 - o.vibration_idle) * np.clip(
            speed / o.vibration_ref_speed_mps, 0.0, 1.0
        )
        f, w = (np.stack([g.rows(t) for g in axes], 1) * scale[:, None] for axes in self.gm)
        return f, w


def _ned_to_llh_rates(lat, h, vel):
    r_n, r_e = radii_array(lat)
    return vel[:, 0] / (r_n + h), vel[:, 1] / ((r_e + h) * np.cos(lat)), -vel[:, 2], r_n, r_e


def _walker_steps(
    cfg: Simulation3DConfig,
    tf: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    r: np.ndarray,
    psi: np.ndarray,
    v_ref: float | None = None,
) -> tuple[np.ndarray, ...]:
    """A walker's steps on the fine grid ``tf`` [s]: the sensor's extra roll and pitch [rad]
    and their rates [rad/s], the bob and surge velocity [m/s, NED] and its rate [m/s²]; faded
    in with the speed ``v`` (m = (v/v_max)², smooth at rest). Zeros without steps."""
    zero = np.zeros(tf.size)
    bob = np.zeros((tf.size, 3))
    bob_dot = np.zeros((tf.size, 3))
    if cfg.step_hz <= 0:
        return zero, zero, zero, zero, bob, bob_dot
    # the whole walk's top speed (its chunks' largest: :func:`_speeds`)
    v_ref = max(float(v.max()), 0.1) if v_ref is None else v_ref
    m, m_dot = (v / v_ref) ** 2, 2.0 * v * a / v_ref**2
    w_s = 2.0 * math.pi * cfg.step_hz
    sway = math.radians(cfg.step_sway_deg)
    # the sensor rolls at half the step rate (left, right) and pitches at the step rate
    d_roll = sway * m * np.sin(0.5 * w_s * tf)
    d_roll_dot = sway * (m_dot * np.sin(0.5 * w_s * tf) + m * 0.5 * w_s * np.cos(0.5 * w_s * tf))
    d_pitch = 0.5 * sway * m * np.sin(w_s * tf)
    d_pitch_dot = 0.5 * sway * (m_dot * np.sin(w_s * tf) + m * w_s * np.cos(w_s * tf))
    # vertical bob and forward surge: accelerations A·sin(ω t), velocities −A/ω·cos(ω t)
    along = np.stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)], axis=1)
    for amp, axis in ((cfg.step_bob_acc, None), (cfg.step_surge_acc, along)):
        vv = -amp / w_s * np.cos(w_s * tf) * m
        vd = amp * np.sin(w_s * tf) * m - amp / w_s * np.cos(w_s * tf) * m_dot
        if axis is None:
            bob[:, 2] += vv
            bob_dot[:, 2] += vd
        else:
            bob += vv[:, None] * axis
            bob_dot += vd[:, None] * axis + (vv * r)[:, None] * np.stack(
                [-np.sin(psi), np.cos(psi), np.zeros_like(psi)], axis=1
            )
    return d_roll, d_roll_dot, d_pitch, d_pitch_dot, bob, bob_dot


def _geodetic_path(cfg: Simulation3DConfig, tf: np.ndarray, vel: np.ndarray) -> tuple:
    """Latitude, longitude [rad], height [m] and the radii of curvature along the path of
    NED velocity ``vel`` from the origin: integrated, then once more with the radii at the
    result — over the whole fine grid at once (SciPy's cumulative Simpson): what
    :func:`simulate_drive_3d` integrates a chunk at a time, and its test's oracle."""
    lat0, lon0, h0 = (
        math.radians(cfg.origin_lat_deg),
        math.radians(cfg.origin_lon_deg),
        cfg.origin_h_m,
    )
    lat = np.full(tf.size, lat0)
    h = np.full(tf.size, h0)
    for _ in range(2):
        dlat, dlon, dh, r_n, r_e = _ned_to_llh_rates(lat, h, vel)
        h = h0 + cumulative_simpson(dh, x=tf, initial=0.0)
        lat = lat0 + cumulative_simpson(dlat, x=tf, initial=0.0)
    dlat, dlon, dh, r_n, r_e = _ned_to_llh_rates(lat, h, vel)
    lon = lon0 + cumulative_simpson(dlon, x=tf, initial=0.0)
    return lat, lon, h, r_n, r_e


def _interval_mean(x: np.ndarray, n_imu: int) -> np.ndarray:
    """What an integrating IMU reports: the mean of ``x`` (fine grid) over each sample
    interval (Simpson over the OVERSAMPLE sub-steps)."""
    out = np.empty((n_imu, x.shape[1]))
    out[0] = x[0]
    xs = x[: (n_imu - 1) * OVERSAMPLE + 1]
    wgt = np.ones(OVERSAMPLE + 1)
    wgt[1:-1:2] = 4.0
    wgt[2:-1:2] = 2.0
    wgt /= 3.0 * OVERSAMPLE
    idx = np.arange(n_imu - 1)[:, None] * OVERSAMPLE + np.arange(OVERSAMPLE + 1)[None, :]
    out[1:] = np.einsum("kj,kjc->kc", np.broadcast_to(wgt, idx.shape), xs[idx])
    return out


def _gnss_fixes(
    cfg: Simulation3DConfig,
    t_g: np.ndarray,
    frac: np.ndarray,
    lo: dict[str, np.ndarray],
    hi: dict[str, np.ndarray],
    errors: tuple[np.ndarray, np.ndarray],
    sigma_factor: float = 1.0,
) -> tuple[np.ndarray, ...]:
    """GNSS fixes at the antenna, on the receiver's own clock (between IMU samples), at times
    ``t_g`` [s]: each epoch's truth interpolated between its two fine points (``lo``, ``hi``:
    attitude, llh, NED velocity, ω_nb, at ``frac`` of the way), with the ``errors`` of
    :class:`_GnssErrors` — noisy llh (rad, rad, m),
    noisy NED velocity, their reported sigmas (the true ones × ``sigma_factor``), the true
    antenna llh and NED velocity."""

    def at(key: str) -> np.ndarray:
        return lo[key] + frac[:, None] * (hi[key] - lo[key])

    lever = np.asarray(cfg.lever_arm_frd_m, float)
    c_g = dcm_from_q_array(q_from_euler_array(at("rpy")))
    lever_ned = _rows_dcm(c_g, lever)
    llh_g = at("llh")
    lat_g, lon_g, h_g = llh_g[:, 0], llh_g[:, 1], llh_g[:, 2]
    rn_g, re_g = radii_array(lat_g)
    ant_lat = lat_g + lever_ned[:, 0] / (rn_g + h_g)
    ant_lon = lon_g + lever_ned[:, 1] / ((re_g + h_g) * np.cos(lat_g))
    ant_h = h_g - lever_ned[:, 2]
    vert = np.array([1.0, 1.0, cfg.gnss_vertical_factor])
    err, vel_noise = errors
    fix_llh = np.stack(
        [
            ant_lat + err[:, 0] / (rn_g + ant_h),
            ant_lon + err[:, 1] / ((re_g + ant_h) * np.cos(ant_lat)),
            ant_h - err[:, 2],
        ],
        axis=1,
    )
    w_g = at("w")
    vel_ant = at("vel") + np.einsum("kij,kj->ki", c_g, np.cross(w_g, lever))
    fix_vel = vel_ant + cfg.gnss_vel_sigma_mps * vel_noise
    std = sigma_factor * np.hypot(cfg.gnss_white_sigma_m, cfg.gnss_gm_sigma_m) * vert
    ant_llh = np.stack([ant_lat, ant_lon, ant_h], axis=1)
    return t_g, fix_llh, fix_vel, std, ant_llh, vel_ant


class _GnssErrors:
    """The fixes' position errors north, east, down [m] (white plus Gauss–Markov, the
    vertical scaled) and their velocities' white noise (standard normals, ×
    ``gnss_vel_sigma_mps`` in :func:`_gnss_fixes`), at the epochs ``t_g`` [s], drawn in the
    whole-log order and served a run of epochs at a time."""

    def __init__(self, cfg: Simulation3DConfig, n: int, rng: np.random.Generator) -> None:
        vert = np.array([1.0, 1.0, cfg.gnss_vertical_factor])
        self.axes = [
            (cfg.gnss_white_sigma_m * vert[i], _Draws(rng, n),
             _GaussMarkov(n, cfg.gnss_gm_sigma_m * vert[i], cfg.gnss_gm_tau_s, rng))
            for i in range(3)
        ]  # fmt: skip
        self.vel = _Draws(rng, n, 3)

    def rows(self, t_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        err = np.stack([s * white.take(t_g.size) + gm.rows(t_g) for s, white, gm in self.axes], 1)
        return err, self.vel.take(t_g.size)


def _rows_dcm(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``c[k] @ x[k]`` (or ``c[k] @ x``) for stacked 3 × 3 ``c`` as sums of elementwise
    products: a row's result does not depend on how many rows there are."""
    x = np.broadcast_to(x, (c.shape[0], 3))
    return c[:, :, 0] * x[:, 0:1] + c[:, :, 1] * x[:, 1:2] + c[:, :, 2] * x[:, 2:3]


CHUNK_IMU = 8192  # IMU intervals the fine grid is built for at a time (memory ∝ this)


def _simpson_intervals(y: np.ndarray, x: np.ndarray, first: int, n_total: int) -> np.ndarray:
    """The integrals of ``y`` over the grid's intervals as :func:`scipy.integrate.
    cumulative_simpson` takes them (its sums of them are the cumulative integral), for the
    points ``x`` of the global grid's indices ``first …`` of ``n_total``: interval i (points
    i, i+1) by the three-point rule over (i, i+1, i+2) where i is even and not the last,
    else over (i−1, i, i+1). Returns those the points given determine (from ``first``,
    which must be even), in order; the same digits as SciPy's, so a grid built piece by
    piece integrates to the whole grid's values."""
    dx = np.diff(x)
    m = y.size
    out = np.full(m - 1, np.nan)

    def rule(x21, x32, f1, f2, f3):
        x31 = x21 + x32
        x21_x31 = x21 / x31
        x21_x32 = x21 / x32
        x21x21_x31x32 = x21_x31 * x21_x32
        coeff1 = 3 - x21_x31
        coeff2 = 3 + x21x21_x31x32 + x21_x31
        coeff3 = -x21x21_x31x32
        return x21 / 6 * (coeff1 * f1 + coeff2 * f2 + coeff3 * f3)

    i = np.arange(m - 1)  # local interval indices
    g = i + first  # global
    last = g == n_total - 2
    fwd = (g % 2 == 0) & ~last & (i + 2 < m)
    k = i[fwd]
    out[k] = rule(dx[k], dx[k + 1], y[k], y[k + 1], y[k + 2])
    back = ((g % 2 == 1) | last) & (i >= 1)
    k = i[back]
    # SciPy's second pass runs the same rule over the reversed grid
    out[k] = rule(dx[k], dx[k - 1], y[k + 1], y[k], y[k - 1])
    n_ok = int(np.argmax(np.isnan(out))) if np.isnan(out).any() else out.size
    return out[:n_ok]


class _Integral:
    """``c0 + cumulative_simpson(y, x, initial=0)`` over a grid given piece by piece:
    :meth:`values` gives the values from the last committed point on (as many as the points
    known determine) and :meth:`commit` moves that point to ``upto``; the running sum adds
    the intervals one by one, as NumPy's cumulative sum does, so the values equal the whole
    grid's."""

    def __init__(self, c0: float, n_total: int) -> None:
        self.c0, self.n_total = c0, n_total
        self.carry = 0.0  # the sum of the intervals before the committed point

    def values(self, y: np.ndarray, x: np.ndarray, first: int) -> np.ndarray:
        """The integral at the points ``first …`` that ``y`` (from ``first``) determines."""
        s = _simpson_intervals(y, x, first, self.n_total)
        res = np.cumsum(np.concatenate([[self.carry], s]))
        return self.c0 + (res + 0.0)

    def commit(self, y: np.ndarray, x: np.ndarray, first: int, upto: int) -> None:
        """Move the committed point from ``first`` to ``upto`` (global indices)."""
        s = _simpson_intervals(y, x, first, self.n_total)
        self.carry = float(np.cumsum(np.concatenate([[self.carry], s[: upto - first]]))[-1])


def _fine_motion(cfg, opts, plans, psi0: float, v_ref: float | None, bumps, tf: np.ndarray):
    """The vehicle's motion on the fine grid's times ``tf`` (closed form: each a function of
    its time alone): speed, acceleration, yaw rate, attitude and its rates, NED velocity and
    its rate, the body rate ω_nb."""
    acc_p, yaw_p, grade_p = plans
    a, jerk, v = _pulse_sums(tf, acc_p)
    v = np.maximum(v + opts.start_speed_mps, 0.0)
    r, r_dot, psi = _pulse_sums(tf, yaw_p)
    psi = psi + psi0
    gam_dot, _, gam = _pulse_sums(tf, grade_p)
    k_roll = math.radians(cfg.roll_per_lateral_acc_deg)
    k_pitch = math.radians(cfg.pitch_per_acc_deg)
    roll = -k_roll * v * r
    roll_dot = -k_roll * (a * r + v * r_dot)
    pitch = gam + k_pitch * a
    pitch_dot = gam_dot + k_pitch * jerk
    d_roll, d_roll_dot, d_pitch, d_pitch_dot, bob, bob_dot = _walker_steps(
        cfg, tf, v, a, r, psi, v_ref
    )
    roll, roll_dot = roll + d_roll, roll_dot + d_roll_dot
    pitch, pitch_dot = pitch + d_pitch, pitch_dot + d_pitch_dot
    if bumps:
        up, up_dot, b_pitch, b_pitch_dot = _bump_motion(tf, bumps)
        bob = bob.copy()
        bob_dot = bob_dot.copy()
        bob[:, 2] -= up  # NED: up is −down
        bob_dot[:, 2] -= up_dot
        pitch, pitch_dot = pitch + b_pitch, pitch_dot + b_pitch_dot
    cg, sg, cp, sp = np.cos(gam), np.sin(gam), np.cos(psi), np.sin(psi)
    vel = v[:, None] * np.stack([cg * cp, cg * sp, -sg], axis=1) + bob
    vel_dot = a[:, None] * np.stack([cg * cp, cg * sp, -sg], axis=1) + v[:, None] * np.stack(
        [-sg * gam_dot * cp - cg * sp * r, -sg * gam_dot * sp + cg * cp * r, -cg * gam_dot], axis=1
    )
    vel_dot = vel_dot + bob_dot
    rpy = np.stack([roll, pitch, psi], axis=1)
    cr, sr, cth, sth = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    w_nb = np.stack(
        [roll_dot - r * sth, pitch_dot * cr + r * sr * cth, -pitch_dot * sr + r * cr * cth], axis=1
    )
    return v, vel, vel_dot, rpy, w_nb


def _speeds(cfg, opts, plans, dt_f: float, n_fine: int):
    """The speed on the fine grid, a chunk at a time: its largest value (the walker's step
    scale) and the fine points at 3 m/s or more (for the humps): their count per chunk and
    each chunk's first fine point."""
    v_max, counts, starts = 0.0, [], []
    step = CHUNK_IMU * OVERSAMPLE
    for p0 in range(0, n_fine, step):
        tf = np.arange(p0, min(p0 + step, n_fine)) * dt_f
        v = np.maximum(_pulse_sums(tf, plans[0])[2] + opts.start_speed_mps, 0.0)
        v_max = max(v_max, float(v.max()))
        counts.append(int((v >= 3.0).sum()))
        starts.append(p0)
    return v_max, counts, starts


def drive_3d_chunks(
    cfg: Simulation3DConfig, seed: int, options: DriveOptions | None = None
) -> Iterator[tuple[str, object]]:
    """One seeded 3-D drive (see the module notes) a chunk at a time: ``("imu", rows)`` for
    each :data:`CHUNK_IMU` IMU samples in time order (``rows``: ``t``, ``f_imu``, ``w_imu``
    and the truth's ``llh``, ``vel_ned``, ``rpy``, ``q_nb``, ``bias_acc``, ``bias_gyro``,
    ``speed`` at them), each followed by ``("gnss", (t, llh, vel_ned, std, antenna llh,
    antenna vel_ned))`` for the fixes whose epochs fall in it (when any do). ``options``:
    the drive's plan, bumps, vibration and declared-sigma factor (:class:`DriveOptions`).

    The fine grid is built a chunk at a time (its closed-form motion, the position
    integrated on, the IMU's interval means taken), and the IMU's errors are drawn a chunk
    at a time too: each whole-log draw of the sensor's noise, its biases' and the
    vibration's driving noise keeps the generator's state where it began and is continued
    chunk by chunk (:class:`_Draws`: a generator's consecutive draws join up exactly), so
    the drive is the one the whole-log draws give, to the last digit, and the memory does
    not grow with the drive's length (the fixes and what a caller keeps aside)."""
    opts = options or DriveOptions()
    rng = np.random.default_rng(seed)
    if opts.plan == "highway":
        plans = highway_plan(cfg, rng, opts.start_speed_mps)
    else:
        plans = drive_plan(cfg, rng)
    dt = 1.0 / cfg.imu_rate_hz
    dt_f = dt / OVERSAMPLE
    n_imu = int(round(cfg.duration_s * cfg.imu_rate_hz)) + 1
    n_fine = (n_imu - 1) * OVERSAMPLE + 1
    psi0 = rng.uniform(-math.pi, math.pi)
    v_ref = None
    if cfg.step_hz > 0 or opts.speed_bumps > 0:
        v_max, counts, starts = _speeds(cfg, opts, plans, dt_f, n_fine)
        v_ref = max(v_max, 0.1)
    bumps = []
    if opts.speed_bumps > 0 and sum(counts) > 0:
        # the humps at random fine points among those at 3 m/s or more (their ranks drawn
        # as numpy draws the points themselves), found chunk by chunk
        ranks = np.sort(rng.choice(sum(counts), size=opts.speed_bumps, replace=False))
        edges = np.cumsum([0, *counts])
        for rk in ranks:
            c = int(np.searchsorted(edges, rk, side="right")) - 1
            p0 = starts[c]
            tf = np.arange(p0, min(p0 + CHUNK_IMU * OVERSAMPLE, n_fine)) * dt_f
            v = np.maximum(_pulse_sums(tf, plans[0])[2] + opts.start_speed_mps, 0.0)
            k = np.flatnonzero(v >= 3.0)[rk - edges[c]]
            bumps.append((float(tf[k]), float(v[k])))

    # the GNSS epochs, each between two fine points (interpolated there)
    t_g = np.arange(0.0137, cfg.duration_s, 1.0 / cfg.gnss_rate_hz)
    n_g = t_g.size
    # the IMU's errors, drawn in the order the whole-log draws take (each continued chunk
    # by chunk), the fixes' errors, then the vibration's: the seeded drives of before
    errs = _ImuErrors(cfg, n_imu, rng)
    gnss_err = _GnssErrors(cfg, n_g, rng)
    shaken = opts.vibration_acc > 0 or opts.vibration_gyro_dps > 0
    vib = _Vibration(opts, n_imu, rng) if shaken else None
    carry = None  # the interval means of the sample a chunk ends on (the next one's first)
    lat0, lon0, h0 = (
        math.radians(cfg.origin_lat_deg),
        math.radians(cfg.origin_lon_deg),
        cfg.origin_h_m,
    )
    # the position: integrated twice over with the radii at the result (see _geodetic_path),
    # three integrals carried from chunk to chunk
    ia_h, ia_lat = _Integral(h0, n_fine), _Integral(lat0, n_fine)
    ib_h, ib_lat = _Integral(h0, n_fine), _Integral(lat0, n_fine)
    ic_lon = _Integral(lon0, n_fine)
    for j0 in range(0, n_imu - 1 if n_imu > 1 else 1, CHUNK_IMU):
        j1 = min(j0 + CHUNK_IMU, n_imu - 1)  # IMU intervals j0 … j1-1
        p0, p1 = j0 * OVERSAMPLE, j1 * OVERSAMPLE  # their fine points, both ends
        q = min(p1 + 2, n_fine - 1)  # two points beyond: what the integrals need
        tf = np.arange(p0, q + 1) * dt_f
        v, vel, vel_dot, rpy, w_nb = _fine_motion(cfg, opts, plans, psi0, v_ref, bumps, tf)
        # pass A: the rates at the origin's latitude and height
        dlat, _, dh, _, _ = _ned_to_llh_rates(np.full(tf.size, lat0), np.full(tf.size, h0), vel)
        h1, lat1 = ia_h.values(dh, tf, p0), ia_lat.values(dlat, tf, p0)
        ia_h.commit(dh, tf, p0, p1)
        ia_lat.commit(dlat, tf, p0, p1)
        m1 = min(h1.size, lat1.size)
        # pass B: at pass A's
        dlat, _, dh, _, _ = _ned_to_llh_rates(lat1[:m1], h1[:m1], vel[:m1])
        h, lat = ib_h.values(dh, tf[:m1], p0), ib_lat.values(dlat, tf[:m1], p0)
        ib_h.commit(dh, tf[:m1], p0, p1)
        ib_lat.commit(dlat, tf[:m1], p0, p1)
        m2 = min(h.size, lat.size)
        # pass C: the longitude at pass B's
        _, dlon, _, r_n, r_e = _ned_to_llh_rates(lat[:m2], h[:m2], vel[:m2])
        lon = ic_lon.values(dlon, tf[:m2], p0)
        ic_lon.commit(dlon, tf[:m2], p0, p1)
        n = p1 - p0 + 1  # the chunk's fine points, both ends
        if lon.size < n:
            raise AssertionError("the fine grid's chunk did not reach its end")
        lat, h, lon, r_n, r_e = lat[:n], h[:n], lon[:n], r_n[:n], r_e[:n]
        v, vel, vel_dot, rpy, w_nb, tf = v[:n], vel[:n], vel_dot[:n], rpy[:n], w_nb[:n], tf[:n]
        q_nb = q_from_euler_array(rpy)
        c_nb = dcm_from_q_array(q_nb)
        w_ie = OMEGA_IE * np.stack([np.cos(lat), np.zeros_like(lat), -np.sin(lat)], axis=1)
        w_en = np.stack(
            [vel[:, 1] / (r_e + h), -vel[:, 0] / (r_n + h), -vel[:, 1] * np.tan(lat) / (r_e + h)],
            axis=1,
        )
        w_ib = w_nb + np.einsum("kji,kj->ki", c_nb, w_ie + w_en)
        g_n = gravity_ned_array(lat, h)
        f_ib = np.einsum("kji,kj->ki", c_nb, vel_dot + np.cross(2.0 * w_ie + w_en, vel) - g_n)
        sl = slice(0, None, OVERSAMPLE)
        wm, fm = _interval_mean(w_ib, j1 - j0 + 1), _interval_mean(f_ib, j1 - j0 + 1)
        if carry is not None:  # sample j0's means are its interval's, the chunk before
            wm[0], fm[0] = carry
        carry = (wm[-1], fm[-1])
        # samples j0 … j1 − 1 (the last chunk: … j1); j1's truth is the next chunk's first
        m = j1 - j0 + (1 if j1 == n_imu - 1 else 0)
        ks = np.arange(j0, j0 + m)
        t_k = (ks * OVERSAMPLE) * dt_f  # the fine grid's points at the IMU's samples
        f_imu, w_imu, b_a, b_g = errs.rows(t_k, fm[:m], wm[:m])
        speed = v[sl][:m]
        if vib is not None:
            # drawn last, so a drive with and without vibration differs by the vibration alone
            vib_f, vib_w = vib.rows(t_k, speed)
            f_imu = f_imu + vib_f
            w_imu = w_imu + vib_w
        yield "imu", {
            "t": t_k, "f_imu": f_imu, "w_imu": w_imu,
            "llh": np.stack([lat[sl], lon[sl], h[sl]], axis=1)[:m], "vel_ned": vel[sl][:m],
            "rpy": rpy[sl][:m], "q_nb": q_nb[sl][:m], "bias_acc": b_a, "bias_gyro": b_g,
            "speed": speed,
        }  # fmt: skip
        # the GNSS epochs whose fine neighbours (j−1, j) are this chunk's
        lo_t = -np.inf if p0 == 0 else tf[0]
        hi_t = np.inf if p1 == n_fine - 1 else tf[-1]  # the last chunk: any later epoch too
        a_g, b_g_ = np.searchsorted(t_g, [lo_t, hi_t], side="right")  # t_g in (lo_t, hi_t]
        if b_g_ > a_g:
            tg = t_g[a_g:b_g_]
            jj = np.clip(np.searchsorted(tf, tg) + p0, 1, n_fine - 1) - p0
            frac = (tg - tf[jj - 1]) / (tf[jj] - tf[jj - 1])
            llh_f = np.stack([lat, lon, h], axis=1)
            pts = (("rpy", rpy), ("llh", llh_f), ("vel", vel), ("w", w_nb))
            g_lo = {key: x[jj - 1] for key, x in pts}
            g_hi = {key: x[jj] for key, x in pts}
            _, fix_llh, fix_vel, std, ant_llh, ant_vel = _gnss_fixes(
                cfg, tg, frac, g_lo, g_hi, gnss_err.rows(tg), opts.gnss_sigma_factor
            )
            if opts.gnss_velocity == "speed-course":
                fix_vel = fix_vel.copy()
                fix_vel[:, 2] = 0.0
            yield "gnss", (tg, fix_llh, fix_vel, np.broadcast_to(std, fix_llh.shape).copy(),
                           ant_llh, ant_vel)  # fmt: skip


def simulate_drive_3d(
    cfg: Simulation3DConfig, seed: int, options: DriveOptions | None = None
) -> Drive3D:
    """Simulate one seeded 3-D drive whole, in memory (:func:`drive_3d_chunks` joined; its
    files are written chunk by chunk by :func:`stream_drive_3d`)."""
    opts = options or DriveOptions()
    parts: dict[str, list] = {"imu": [], "gnss": []}
    for kind, x in drive_3d_chunks(cfg, seed, opts):
        parts[kind].append(x)
    rows = {k: np.concatenate([p[k] for p in parts["imu"]]) for k in parts["imu"][0]}
    g = (
        [np.concatenate([p[i] for p in parts["gnss"]]) for i in range(6)]
        if parts["gnss"]
        else [np.empty((0, 3)) for _ in range(6)]
    )
    t_g, fix_llh, fix_vel, std, ant_llh, ant_vel = g
    truth = {k: rows[k] for k in ("t", "llh", "vel_ned", "rpy", "q_nb", "bias_acc",
                                  "bias_gyro", "speed")}  # fmt: skip
    truth |= {"gnss_llh": ant_llh, "gnss_vel_ned": ant_vel}
    return Drive3D(rows["t"], rows["w_imu"], rows["f_imu"], t_g.reshape(-1), fix_llh, fix_vel,
                   std, truth, cfg, seed, opts)  # fmt: skip


IMU_HEADER = "t,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z"
# GPS seconds to the microsecond (12 digits kept 0.01 s: a 200 Hz log's every other sample
# repeated its neighbour's time), the sensor to 12 digits
IMU_FMT = ["%.6f"] + ["%.12g"] * 6


class _DriveFiles:
    """``imu.csv``, ``gnss.pos`` and ``truth.pos`` of a drive written as its pieces come:
    the IMU's rows (the generic IMU CSV: GPS seconds, SI units, the IMU's axes), the fixes
    (RTKLIB, the antenna's, with velocities and their sigmas or positions alone) and the
    truth at 10 Hz (the antenna's error-free track, the point the fixes describe, as a real
    log's RTK truth is: the 3-D scores compare it, pipeline.score.antenna_llh)."""

    def __init__(self, paths: dict, cfg: Simulation3DConfig, opts: DriveOptions,
                 velocities: bool) -> None:  # fmt: skip
        from pfnav.io.writers import PosWriter

        self.cfg, self.opts, self.velocities = cfg, opts, velocities
        self.step = max(1, int(round(cfg.imu_rate_hz / 10.0)))  # truth every step-th sample
        self.n_imu = self.n_fix = 0
        self.imu = self.gnss = self.truth = None
        try:
            self.imu = open(paths["imu.csv"], "w")  # noqa: SIM115 — closed by close()
            self.imu.write(IMU_HEADER + "\n")
            self.gnss = PosWriter(paths["gnss.pos"], 5, "pfnav simulate --model strapdown",
                                  velocities, "simulated GPS fixes (antenna)")  # fmt: skip
            self.truth = PosWriter(paths["truth.pos"], 1,
                                   "pfnav simulate --model strapdown (truth)", False,
                                   "simulated truth (antenna)")  # fmt: skip
        except BaseException:
            self.close()
            raise

    def imu_rows(self, t: np.ndarray, f_imu: np.ndarray, w_imu: np.ndarray, t_truth: np.ndarray,
                 llh: np.ndarray, q_nb: np.ndarray) -> None:  # fmt: skip
        """The IMU's rows (its stamps ``t`` [s]) and, every 10 Hz, the truth's (``t_truth``
        [s], llh, q_nb at the same samples)."""
        t0 = self.cfg.start_gpst_s
        np.savetxt(self.imu, np.column_stack([t + t0, f_imu, w_imu]), delimiter=",",
                   fmt=IMU_FMT)  # fmt: skip
        on = np.arange(self.n_imu, self.n_imu + t.size) % self.step == 0
        self.n_imu += t.size
        if not on.any():
            return
        llh, t_tr = llh[on], t_truth[on]
        lever_ned = _rows_dcm(
            dcm_from_q_array(q_nb[on]), np.asarray(self.cfg.lever_arm_frd_m, float)
        )
        rn, re = radii_array(llh[:, 0])
        ant = np.stack(
            [
                llh[:, 0] + lever_ned[:, 0] / (rn + llh[:, 2]),
                llh[:, 1] + lever_ned[:, 1] / ((re + llh[:, 2]) * np.cos(llh[:, 0])),
                llh[:, 2] - lever_ned[:, 2],
            ],
            axis=1,
        )
        self.truth.write(t_tr + t0, np.degrees(ant[:, 0]), np.degrees(ant[:, 1]), ant[:, 2],
                         np.zeros((t_tr.size, 3)))  # fmt: skip

    def fixes(
        self, t: np.ndarray, llh: np.ndarray, vel_ned: np.ndarray, std_ned: np.ndarray
    ) -> None:
        enu = np.stack([std_ned[:, 1], std_ned[:, 0], std_ned[:, 2]], axis=1)
        vel_enu = np.stack([vel_ned[:, 1], vel_ned[:, 0], -vel_ned[:, 2]], 1)
        sd = np.full_like(vel_enu, self.opts.gnss_sigma_factor * self.cfg.gnss_vel_sigma_mps)
        self.gnss.write(t + self.cfg.start_gpst_s, np.degrees(llh[:, 0]), np.degrees(llh[:, 1]),
                        llh[:, 2], enu, vel_enu if self.velocities else None,
                        sd if self.velocities else None)  # fmt: skip
        self.n_fix += t.size

    def close(self) -> None:
        for f in (self.imu, self.gnss, self.truth):
            if f is not None:
                f.close()


def _write_files(od, out, cfg, opts, seed, velocities: bool, what: str, pieces) -> dict:
    """The drive's files from ``pieces`` (``("imu", rows)`` and ``("gnss", fixes)`` as
    :func:`drive_3d_chunks` gives them), then ``config.toml``."""
    names = ("imu.csv", "gnss.pos", "truth.pos")
    with od.writing(names[0]) as p0, od.writing(names[1]) as p1, od.writing(names[2]) as p2:
        files = _DriveFiles(dict(zip(names, (p0, p1, p2), strict=True)), cfg, opts, velocities)
        try:
            for kind, x in pieces:
                if kind == "imu":
                    # the truth on its own clock (a drive given clock errors has moved the
                    # IMU's stamps, not the truth's: with_clock_errors)
                    files.imu_rows(x["t"], x["f_imu"], x["w_imu"], x.get("t_truth", x["t"]),
                                   x["llh"], x["q_nb"])  # fmt: skip
                else:
                    files.fixes(*x[:4])
        finally:
            files.close()
    od.write_text("config.toml", run_config_text(cfg, what, seed))
    if od is not out:
        od.remove_stale()
    return {"imu_samples": files.n_imu, "fixes": files.n_fix}


def write_drive_3d(d: Drive3D, out, velocities: bool = True, what: str = "") -> dict:
    """Write a simulated 3-D drive as a user's logs: ``imu.csv``, ``gnss.pos`` and
    ``truth.pos`` (:class:`_DriveFiles`) and ``config.toml``, what a run must be told (the
    antenna's lever arm: :func:`run_config_text`; ``what`` names the simulation in its first
    line). ``out``: a folder (checked first: pfnav replaces only its own files,
    :mod:`pfnav.io.outdir`) or an :class:`~pfnav.io.outdir.OutputDir` planned for them.
    :func:`stream_drive_3d` writes the same files, byte for byte, without holding the
    drive."""
    tr = d.truth
    rows = {"t": d.imu_t, "f_imu": d.f_imu, "w_imu": d.w_imu, "t_truth": tr["t"],
            "llh": tr["llh"], "q_nb": tr["q_nb"]}  # fmt: skip
    pieces = [("imu", rows), ("gnss", (d.gnss_t, d.gnss_llh, d.gnss_vel_ned, d.gnss_std_ned))]
    return _write_files(_planned(out), out, d.config, d.options, d.seed, velocities, what, pieces)


def stream_drive_3d(
    cfg: Simulation3DConfig,
    seed: int,
    out,
    options: DriveOptions | None = None,
    velocities: bool = True,
    what: str = "",
) -> dict:
    """Simulate a seeded 3-D drive and write its files as :func:`write_drive_3d` writes
    them (byte for byte), a chunk at a time (:func:`drive_3d_chunks`): every row written as
    it is made, nothing of the drive kept — the memory does not grow with the drive's length
    (``pfnav simulate --model strapdown``; ``benchmarks/sim_memory.py``)."""
    opts = options or DriveOptions()
    pieces = drive_3d_chunks(cfg, seed, opts)
    return _write_files(_planned(out), out, cfg, opts, seed, velocities, what, pieces)


def _planned(out):
    from pfnav.io.outdir import OutputDir, plan_output
    from pfnav.sim import DRIVE_3D_FILES, SIMULATE_FAMILY

    if isinstance(out, OutputDir):
        return out
    return plan_output(out, "simulate", DRIVE_3D_FILES, family=SIMULATE_FAMILY)


def run_overrides(cfg: Simulation3DConfig) -> dict:
    """What a run on a simulated drive must be told that its files cannot say, as
    :func:`pfnav.config.load_config` overrides: the antenna's lever arm (a run does not
    assume the simulator's)."""
    return {"strapdown.lever_arm_frd_m": [float(x) for x in cfg.lever_arm_frd_m]}


def run_config_text(cfg: Simulation3DConfig, what: str = "", seed: int | None = None) -> str:
    """``config.toml`` beside a simulated drive's files: :func:`run_overrides` as a
    configuration (``pfnav run --config sim/config.toml``), as a user writes one for a log:
    what a user of such a vehicle would know and the files cannot say (the lever arm,
    measured on the vehicle), so the run does not lean on pfnav's default; the noise, the
    mount and the clock are the log's to give. ``what``/``seed`` name the simulation."""
    name = f"pfnav simulate{(' ' + what) if what else ''}" + (
        f", seed {seed}" if seed is not None else ""
    )
    lines = [
        f"# {name}: what the simulated files cannot say",
        "# (pfnav run --config this --imu imu.csv --gnss gnss.pos --truth truth.pos)",
    ]
    sections: dict[str, list[str]] = {}
    for dotted, value in run_overrides(cfg).items():
        sec, key = dotted.split(".")
        sections.setdefault(sec, []).append(f"{key} = {value!r}")
    for sec, body in sections.items():
        lines += [f"[{sec}]", *body]
    return "\n".join(lines) + "\n"


def walking_config(**overrides) -> Simulation3DConfig:
    """A walker carrying a consumer IMU and an RTK receiver (cf. walk0827): 1.2–1.5 m/s,
    tight turns (up to 180° at 70°/s), two stops, steps at 1.9 Hz (1.5 m/s² of bob, 0.8 m/s²
    of surge, 3° of sway), no grade or suspension, the sensor in the hand held upside down and
    turned, antenna with it; RTK-like fixes (2 cm white, 5 cm/s velocities)."""
    base = {
        "duration_s": 180.0,
        "static_s": 10.0,
        "max_speed_mps": 1.5,
        "max_lateral_acc": 1.5,
        "max_yaw_rate_dps": 70.0,
        "max_turn_deg": 180.0,
        "max_grade_deg": 0.0,
        "stops": 2,
        "roll_per_lateral_acc_deg": 0.0,
        "pitch_per_acc_deg": 0.0,
        "step_hz": 1.9,
        "mount_rpy_deg": [180.0, 0.0, -90.0],
        "lever_arm_frd_m": [0.0, 0.0, 0.0],
        "acc_noise_density": 0.01,
        "gyro_noise_density_dps": 0.1,
        "gyro_bias_turn_on_dps": 0.5,
        "gnss_white_sigma_m": 0.02,
        "gnss_gm_sigma_m": 0.0,
        "gnss_vel_sigma_mps": 0.05,
    }
    base.update(overrides)
    return Simulation3DConfig(**base)


def with_clock_errors(d: Drive3D, imu_offset_s: float = 0.0, vel_lag_s: float = 0.0) -> Drive3D:
    """A copy of a drive whose IMU stamps its samples ``imu_offset_s`` early (the offset to
    add to its stamps is ``imu_offset_s`` [s]) and whose receiver reports each velocity
    ``vel_lag_s`` [s] late (the antenna's velocity at t − lag, with the same noise): the
    clock and the lag the read stage must find (:mod:`pfnav.nav.alignment`). The IMU's own
    velocity (the truth's, 100 Hz) carries the lag; the lever arm's share changes by its
    turn rate's change over the lag, second order."""
    from dataclasses import replace

    tv, v = d.truth["t"], d.truth["vel_ned"]
    late = np.column_stack([np.interp(d.gnss_t - vel_lag_s, tv, v[:, a]) for a in range(3)])
    now = np.column_stack([np.interp(d.gnss_t, tv, v[:, a]) for a in range(3)])
    return replace(d, imu_t=d.imu_t - imu_offset_s, gnss_vel_ned=d.gnss_vel_ned + late - now)


def raw_for_drive(d: Drive3D, nav, multipath=(), seed: int = 0) -> tuple:
    """The raw measurements of a simulated drive's antenna (:mod:`pfnav.gnss.simulate`:
    the satellites of ``nav``, a RINEX navigation file or a u-blox log's navigation
    messages, with ``multipath`` injected), and the antenna's first ECEF position; the
    drive's clock must lie where the navigation data serve (``config.start_gpst_s``:
    :func:`pfnav.gnss.simulate.nav_epoch`)."""
    from pathlib import Path

    import pymap3d

    from pfnav.gnss.ephemeris import decode_ubx_navigation, read_rinex_nav
    from pfnav.gnss.simulate import simulate_observations
    from pfnav.io.ubx import looks_like_ubx

    eph = decode_ubx_navigation(nav) if looks_like_ubx(Path(nav)) else read_rinex_nav(nav)
    llh = d.truth["gnss_llh"]
    pos = np.stack(pymap3d.geodetic2ecef(llh[:, 0], llh[:, 1], llh[:, 2], deg=False), axis=1)
    lat, lon = llh[:, 0], llh[:, 1]
    v = d.truth["gnss_vel_ned"]
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    vel = np.stack(
        [
            -sl * co * v[:, 0] - so * v[:, 1] - cl * co * v[:, 2],
            -sl * so * v[:, 0] + co * v[:, 1] - cl * so * v[:, 2],
            cl * v[:, 0] - sl * v[:, 2],
        ],
        axis=1,
    )
    rng = np.random.default_rng([seed, 24])  # apart from the drive's own draws
    obs = simulate_observations(
        d.gnss_t + d.config.start_gpst_s, pos, vel, eph, rng, tuple(multipath)
    )
    return obs, pos[0]
