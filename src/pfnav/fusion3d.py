"""3-D strapdown fusion (``--model strapdown``): alignment, the filter run, and its scoring.

The IMU reaches this module in the vehicle frame (FRD). Alignment, from the data:

- standstill is detected from the IMU (moving standard deviations of |f| and |ω| below the
  configured thresholds);
- roll and pitch from the mean specific force of the last standstill before the start, the
  gyro biases' initial values from its mean rate (minus the Earth's rate);
- the filter starts at the first fix whose speed reaches ``align_speed_mps``: position and
  velocity from that fix (antenna minus lever arm), heading from its course (the vehicle moves
  along its forward axis).

The EKF is the kernel with one navigator; the RBPF spreads its particles' initial headings
(``rbpf_heading_spread_deg``) around the course.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pfnav.config import PfnavConfig, StrapdownConfig
from pfnav.evaluate.outages import Outage, apply_outages, outage_metrics
from pfnav.filters.ins import (
    COUNT_FLOORED,
    COUNT_NONFINITE,
    N_OPT,
    OPT_COV_EVERY,
    OPT_ESS,
    OPT_GATE_RELEASE,
    OPT_GNSS_VEL,
    OPT_JITTER_MIN,
    OPT_NHC,
    OPT_NHC_EVERY,
    OPT_NHC_MIN_SPEED,
    OPT_OUT_EVERY,
    OPT_RESAMPLER,
    OPT_ROUGHEN,
    OPT_ZUPT,
    OPT_ZUPT_EVERY,
    OPT_ZUPT_MAX_SPEED,
    ins_bank_run,
)
from pfnav.filters.particle import FilterDegeneracyError
from pfnav.filters.resampling import RESAMPLER_CODES
from pfnav.io.tables import InputError
from pfnav.models.strapdown import StrapdownModel
from pfnav.nav.alignment import detect_platform, mount_rotation
from pfnav.nav.earth import OMEGA_IE, radii_array
from pfnav.nav.frames import axis_map, rotation_rpy, static_mask
from pfnav.nav.mechanization import q_from_euler, q_from_euler_array, q_to_dcm


@dataclass
class Fixes3D:
    """GNSS fixes for the 3-D filters: time [s, run clock], antenna llh (rad, rad, m), NED
    velocity [m/s] (NaN: none), NED sigmas [m] and [m/s] (NaN: none reported)."""

    t: np.ndarray
    llh: np.ndarray
    vel_ned: np.ndarray
    std_ned: np.ndarray
    vel_std_ned: np.ndarray


@dataclass
class InsSolution:
    """The output of a 3-D run, at the output times ``t`` [s, run clock]."""

    t: np.ndarray
    llh: np.ndarray
    vel_ned: np.ndarray
    rpy: np.ndarray
    bias_acc: np.ndarray
    bias_gyro: np.ndarray
    std: np.ndarray  # (K, 15): the error states' standard deviations
    ess: np.ndarray
    counts: dict
    start_index: int
    info: dict = field(default_factory=dict)
    time_offset: np.ndarray | None = None  # (K,) the estimated residual IMU time offset [s]


def detect_static(t: np.ndarray, w_frd: np.ndarray, f_frd: np.ndarray, c: StrapdownConfig):
    """Standstill samples, from the IMU alone (see the module notes)."""
    return static_mask(
        t, f_frd, w_frd, c.static_window_s, c.static_acc_std, math.radians(c.static_gyro_std_dps)
    )


def platform_settings(c: StrapdownConfig, speed: np.ndarray) -> tuple[StrapdownConfig, dict]:
    """The strapdown settings for the platform (``c.platform``, or told from the fixes'
    speeds — :func:`pfnav.nav.alignment.detect_platform`) and how it was found.

    A vehicle keeps the non-holonomic constraint as configured. A walker carries the sensor
    facing roughly where they go, but a hand sways and the steps bob: no rigid constraint,
    only the sensor's sideways and vertical velocity near zero with ``walking_sigma_mps``
    (from walking pace up, no lever arm to a rear axle; its sigma still grows with the yaw
    rate by ``nhc_turn_sigma_m``: in a tight turn the hand swings the sensor across the path),
    and a wider initial heading (the sensor's yaw to the walking direction wanders by several
    degrees)."""

    if c.platform == "auto":
        platform, why = detect_platform(speed)
    else:
        platform, why = c.platform, "configured"
    if platform == "pedestrian":
        c = c.model_copy(
            update={
                "nhc": True,
                "nhc_sigma_mps": c.walking_sigma_mps,
                "nhc_min_speed_mps": c.align_speed_mps,
                "nhc_lever_arm_frd_m": [0.0, 0.0, 0.0],
                "init_heading_sigma_deg": max(c.init_heading_sigma_deg, 15.0),
                "rbpf_heading_spread_deg": max(c.rbpf_heading_spread_deg, 20.0),
            }
        )
    return c, {"platform": platform, "how": why}


def _tilt_in_motion(
    f_frd: np.ndarray, t: np.ndarray, k0: int, fixes: Fixes3D, j0: int, vel_ned: np.ndarray
) -> tuple[float, float]:
    """Roll and pitch [rad] of the platform at ``t[k0]`` while it moves: its specific force
    (averaged over a second) against what the GNSS acceleration says it must be there,
    f_n = a_n − g_n, seen in the level frame turned to the course. Levelling on f alone
    would read a 1 m/s² acceleration as 6° of tilt."""
    win = (t >= t[k0] - 0.5) & (t <= t[k0] + 0.5)
    f_b = f_frd[win].mean(axis=0)
    near = np.abs(fixes.t - fixes.t[j0]) <= 1.0
    a_n = np.gradient(vel_ned, fixes.t, axis=0)[near].mean(axis=0)
    a_n = np.where(np.isfinite(a_n), a_n, 0.0)
    f_n = a_n - np.array([0.0, 0.0, 9.80665])
    yaw = math.atan2(vel_ned[j0, 1], vel_ned[j0, 0])
    cy, sy = math.cos(yaw), math.sin(yaw)
    f_h = np.array([cy * f_n[0] + sy * f_n[1], -sy * f_n[0] + cy * f_n[1], f_n[2]])

    def tilt(f):  # the tilt a frame at rest with specific force f would have
        return math.atan2(-f[1], -f[2]), math.atan2(f[0], math.hypot(f[1], f[2]))

    (rb, pb), (rh, ph) = tilt(f_b), tilt(f_h)
    return rb - rh, pb - ph


def fix_velocities(cfg: PfnavConfig, fixes: Fixes3D) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each fix's horizontal speed [m/s], its sigma [m/s] and its NED course velocity (N, E)
    [m/s]: the reported velocities, or without them the slope of the positions smoothed over
    ``[gnss] smoothing_s`` (the difference of two noisy fixes a quarter second apart is no
    speed at all) with that slope's own sigma."""
    c = cfg.strapdown
    speed = np.hypot(fixes.vel_ned[:, 0], fixes.vel_ned[:, 1])
    vel_sd = np.hypot(fixes.vel_std_ned[:, 0], fixes.vel_std_ned[:, 1])
    vel_sd = np.where(np.isfinite(vel_sd), vel_sd, math.sqrt(2.0) * c.gnss_vel_sigma_mps)
    if np.isfinite(speed).any():
        return speed, vel_sd, fixes.vel_ned[:, :2]
    from scipy.signal import savgol_filter

    r_n, r_e = radii_array(fixes.llh[:, 0])
    north = (fixes.llh[:, 0] - fixes.llh[0, 0]) * (r_n + fixes.llh[:, 2])
    east = (fixes.llh[:, 1] - fixes.llh[0, 1]) * (r_e + fixes.llh[:, 2])
    east *= np.cos(fixes.llh[:, 0])
    dt_fix = float(np.median(np.diff(fixes.t)))
    win = max(5, int(round(cfg.gnss.smoothing_s / dt_fix)) | 1)
    if win < fixes.t.size:
        north, east = (savgol_filter(x, win, 2) for x in (north, east))
    course_vel = np.stack([np.gradient(north, fixes.t), np.gradient(east, fixes.t)], axis=1)
    speed = np.hypot(course_vel[:, 0], course_vel[:, 1])
    # the slope of a least-squares fit over `win` fixes dt apart has the sigma
    # σ_p·√(12 / (n(n²−1)))/dt per axis (two axes: ×√2)
    pos_sd = np.nanmedian(fixes.std_ned[:, :2]) if np.isfinite(fixes.std_ned).any() else None
    pos_sd = c.gnss_sigma_m if pos_sd is None or not pos_sd > 0 else float(pos_sd)
    vel_sd[:] = pos_sd * math.sqrt(2 * 12.0 / (win * (win * win - 1))) / dt_fix
    return speed, vel_sd, course_vel


def choose_start(
    c: StrapdownConfig,
    t: np.ndarray,
    fixes: Fixes3D,
    static: np.ndarray,
    keep: np.ndarray,
    speed: np.ndarray,
    vel_sd: np.ndarray,
) -> tuple[int, int, float, float]:
    """The fix to start at and its IMU sample, with the course's and the heading's sigma
    [deg]: the first fix fast enough that its course gives the heading to
    ``init_heading_sigma_deg`` (the course's sigma is the velocity's over the speed), at a
    time the IMU does not call a standstill (noisy fixes without velocities can look fast
    while the vehicle stands); failing that, the first fast enough, its heading as uncertain
    as its course (the RBPF spreads its hypotheses that wide, over the whole circle when the
    course says nothing)."""
    k_fix = np.clip(np.searchsorted(t, fixes.t), 0, t.size - 1)
    moving = ~static[k_fix]
    usable = keep & (speed >= c.align_speed_mps) & (fixes.t > t[0] + 0.5) & moving
    cand = np.nonzero(usable & (speed * math.radians(c.init_heading_sigma_deg) >= vel_sd))[0]
    if cand.size == 0:
        cand = np.nonzero(usable)[0]
    if cand.size == 0:
        raise InputError(
            f"no GNSS fix reaches {c.align_speed_mps} m/s while the IMU moves: cannot find "
            "the heading to start from (fixes that never move?)"
        )
    j0 = int(cand[0])
    course_sd_deg = min(180.0, math.degrees(vel_sd[j0] / max(speed[j0], 1e-9)))
    heading_sd_deg = max(c.init_heading_sigma_deg, course_sd_deg)
    k0 = int(np.searchsorted(t, fixes.t[j0]))
    if k0 >= t.size - 2:
        raise InputError("the IMU log ends before the vehicle moves")
    return j0, k0, course_sd_deg, heading_sd_deg


def standstill_before(
    c: StrapdownConfig,
    t: np.ndarray,
    w_frd: np.ndarray,
    f_frd: np.ndarray,
    fixes: Fixes3D,
    static: np.ndarray,
    keep: np.ndarray,
    speed: np.ndarray,
    k0: int,
) -> tuple[np.ndarray | None, np.ndarray | None, dict | None]:
    """The median specific force [m/s²] and rate [rad/s] (FRD) of the last standstill before
    IMU sample ``k0``, and where it was; Nones without one. A standstill is where the fixes
    (when there are any) say the vehicle stood and the IMU agrees: the IMU alone takes a slow
    creep for one, and one bad second of "static" sets the gyro bias wrong."""
    slow = np.ones(k0, bool)
    if np.isfinite(fixes.vel_ned[:, :2]).all(axis=1).any():
        ok = keep & np.isfinite(speed)
        # a receiver's speed at rest is its velocity noise: allow three of its sigmas
        vsd = np.hypot(fixes.vel_std_ned[:, 0], fixes.vel_std_ned[:, 1])
        thr = c.align_static_speed_mps + 3.0 * np.where(np.isfinite(vsd), vsd, 0.0)
        slow = np.interp(t[:k0], fixes.t[ok], speed[ok] - thr[ok]) < 0.0
    stand = slow & static[:k0]
    sel = _last_run(slow)
    if stand[sel].sum() >= 50:
        sel = sel[stand[sel]]
    if sel.size < 50:
        return None, None, None
    # medians: a second of creeping into a turn among half a minute of standing must not set
    # the gyro bias
    info = {"from_s": float(t[sel[0]]), "to_s": float(t[sel[-1]]), "samples": sel.size}
    return np.median(f_frd[sel], axis=0), np.median(w_frd[sel], axis=0), info


def initial_covariance(
    c: StrapdownConfig,
    model: StrapdownModel,
    pos_sd: np.ndarray,
    lever_ned: np.ndarray,
    heading_sd_deg: float,
    gyro_bias_sd_dps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The error state's prior covariance and the GNSS Gauss–Markov sigmas per NED axis [m]."""
    n = model.n_states
    diag = np.concatenate(
        [
            pos_sd**2 + np.sum(lever_ned**2) * 0.01,
            np.full(3, c.init_vel_sigma_mps**2),
            np.radians([c.init_tilt_sigma_deg, c.init_tilt_sigma_deg, heading_sd_deg]) ** 2,
            np.full(3, c.acc_bias_sigma**2),
            np.full(3, math.radians(gyro_bias_sd_dps) ** 2),
        ]
    )
    if model.scale_factors:
        diag = np.concatenate(
            [diag, np.full(3, c.acc_scale_sigma**2), np.full(3, c.gyro_scale_sigma**2)]
        )
    gm = np.array([1.0, 1.0, c.gnss_gm_vertical_factor]) * c.gnss_gm_sigma_m
    if c.gnss_gm_sigma_m > 0:
        diag = np.concatenate([diag, gm**2])
    if model.time_offset:
        diag = np.concatenate([diag, [c.time_offset_sigma_s**2]])
    p0 = np.zeros((n, n))
    p0[np.diag_indices(n)] = diag
    if c.gnss_gm_sigma_m > 0:
        # the first fix carries the GNSS error: position error = e + white, ê = 0 (error −e)
        ie = 21 if model.scale_factors else 15
        for a in range(3):
            p0[a, ie + a] = p0[ie + a, a] = -(gm[a] ** 2)
    return p0, gm


def kernel_options(cfg: PfnavConfig, c: StrapdownConfig, t: np.ndarray) -> np.ndarray:
    """The kernel's option vector (layout ``OPT_*`` of :mod:`pfnav.filters.ins`)."""
    opts = np.zeros(N_OPT)
    imu_rate = 1.0 / float(np.median(np.diff(t)))
    opts[OPT_NHC] = 1.0 if c.nhc else 0.0
    opts[OPT_NHC_EVERY] = max(1, round(imu_rate / c.nhc_rate_hz))
    opts[OPT_NHC_MIN_SPEED] = c.nhc_min_speed_mps
    opts[OPT_ZUPT] = 1.0 if c.zupt else 0.0
    opts[OPT_ZUPT_EVERY] = max(1, round(imu_rate / c.zupt_rate_hz))
    opts[OPT_GNSS_VEL] = 1.0 if c.gnss_velocity else 0.0
    opts[OPT_ESS] = cfg.filter.ess_threshold if cfg.filter.resample == "ess" else 1.01
    opts[OPT_ROUGHEN] = cfg.filter.roughening
    opts[OPT_RESAMPLER] = RESAMPLER_CODES[cfg.filter.resampler]
    opts[OPT_OUT_EVERY] = 1 if c.output_rate_hz <= 0 else max(1, round(imu_rate / c.output_rate_hz))
    opts[OPT_GATE_RELEASE] = c.gnss_gate_release
    opts[OPT_ZUPT_MAX_SPEED] = c.zupt_max_speed_mps
    opts[OPT_JITTER_MIN] = math.radians(c.rbpf_heading_jitter_deg)
    opts[OPT_COV_EVERY] = max(1, round(imu_rate / c.covariance_rate_hz))
    return opts


def fix_sigmas(
    c: StrapdownConfig, fixes: Fixes3D, gm: np.ndarray, course_vel: np.ndarray
) -> np.ndarray:
    """The white sigma [m] per fix and NED axis the filter takes: the reported, less the slow
    part its Gauss–Markov state carries, widened by the IMU clock's uncertainty, floored."""
    std = fixes.std_ned
    if c.gnss_gm_sigma_m > 0:
        # a receiver's sigma is its whole error; the Gauss-Markov state takes its slow part
        std = np.sqrt(np.clip(std**2 - gm**2, 0.0, None))
    if not c.estimate_time_offset:
        # the IMU's clock is known to the fixes' only to time_offset_sigma_s: a timing error
        # dt puts the fix v*dt along each axis from where the IMU's track is at that time
        v_h = np.nan_to_num(course_vel)
        v_d = np.nan_to_num(fixes.vel_ned[:, 2])
        std = np.hypot(std, np.column_stack([v_h, v_d]) * c.time_offset_sigma_s)
    return np.maximum(std, c.gnss_sigma_floor_m)


def initial_state(
    c: StrapdownConfig,
    t: np.ndarray,
    f_frd: np.ndarray,
    fixes: Fixes3D,
    j0: int,
    k0: int,
    course_vel: np.ndarray,
    f_mean: np.ndarray | None,
    w_mean: np.ndarray | None,
) -> tuple:
    """The navigator's start at fix ``j0``: roll, pitch, yaw [rad] (levelled at the standstill
    before it when there was one, else from the specific force against the GNSS acceleration;
    the heading from the course), the gyro bias [rad/s] from the standstill, the IMU's
    position (rad, rad, m) and NED velocity [m/s] from the fix through the lever arm, the
    lever arm in NED [m], and how the start was found."""
    if f_mean is not None:
        roll = math.atan2(-f_mean[1], -f_mean[2])
        pitch = math.atan2(f_mean[0], math.hypot(f_mean[1], f_mean[2]))
        how = "levelled at the standstill before it, heading from the course"
    else:
        vel_for_tilt = np.column_stack([course_vel, np.nan_to_num(fixes.vel_ned[:, 2])])
        roll, pitch = _tilt_in_motion(f_frd, t, k0, fixes, j0, vel_for_tilt)
        how = (
            "in motion: tilt from the specific force against the GNSS acceleration, "
            "heading from the course"
        )
    yaw = math.atan2(course_vel[j0, 1], course_vel[j0, 0])
    q0 = q_from_euler(roll, pitch, yaw)
    c_nb = q_to_dcm(q0)
    lat0 = fixes.llh[j0, 0]
    bg0 = np.zeros(3)
    if w_mean is not None:
        w_ie = OMEGA_IE * np.array([math.cos(lat0), 0.0, -math.sin(lat0)])
        bg0 = w_mean - c_nb.T @ w_ie
    # position and velocity of the IMU from the fix
    lever_ned = c_nb @ np.asarray(c.lever_arm_frd_m, float)
    r_n, r_e = radii_array(lat0)
    llh0 = fixes.llh[j0].copy()
    llh0[0] -= lever_ned[0] / (r_n + llh0[2])
    llh0[1] -= lever_ned[1] / ((r_e + llh0[2]) * math.cos(lat0))
    llh0[2] += lever_ned[2]
    v0 = fixes.vel_ned[j0].copy()
    if not np.isfinite(v0).all():
        v0 = np.array([course_vel[j0, 0], course_vel[j0, 1], 0.0])
    return roll, pitch, yaw, bg0, llh0, v0, lever_ned, how


def heading_hypotheses(
    c: StrapdownConfig,
    roll: float,
    pitch: float,
    yaw: float,
    v0: np.ndarray,
    course_sd_deg: float,
    n_p: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The RBPF's particles' attitudes (quaternions) and NED velocities: headings spread
    about ``yaw`` [rad] by the course's sigma (at least ``rbpf_heading_spread_deg``), over the
    whole circle when the course says nothing; each hypothesis drives forward along its own
    nose — a shared velocity vector would let the non-holonomic constraint "measure" the
    heading from it."""
    spread = math.radians(max(c.rbpf_heading_spread_deg, course_sd_deg))
    if course_sd_deg >= 90.0:
        yaws = yaw + rng.uniform(-math.pi, math.pi, n_p)
    else:
        yaws = yaw + spread * rng.standard_normal(n_p)
    q = q_from_euler_array(np.stack([np.full(n_p, roll), np.full(n_p, pitch), yaws], 1))
    vel0 = np.tile(v0, (n_p, 1))
    v_h = math.hypot(v0[0], v0[1])
    vel0[:, 0] = v_h * np.cos(yaws)
    vel0[:, 1] = v_h * np.sin(yaws)
    return q, vel0


def run_ins(
    cfg: PfnavConfig,
    t: np.ndarray,
    w_frd: np.ndarray,
    f_frd: np.ndarray,
    fixes: Fixes3D,
    method: str,
    outages: list[Outage] | None = None,
    particles: int | None = None,
    seed: int | None = None,
    static: np.ndarray | None = None,
) -> InsSolution:
    """Align and run the EKF (``method="ekf"``) or the RBPF (``"rbpf"``) over a log."""
    cfg, gm_info = gnss_error_settings(cfg, fixes)
    cfg, noise_info = noise_settings(cfg, t, w_frd, f_frd)
    c = cfg.strapdown
    if static is None:
        static = detect_static(t, w_frd, f_frd, c)
    keep = apply_outages(fixes.t, outages or [], float(t[-1]))
    speed, vel_sd, course_vel = fix_velocities(cfg, fixes)
    c, platform_info = platform_settings(c, speed)
    model = StrapdownModel.from_config(c)
    j0, k0, course_sd_deg, heading_sd_deg = choose_start(c, t, fixes, static, keep, speed, vel_sd)
    f_mean, w_mean, static_info = standstill_before(
        c, t, w_frd, f_frd, fixes, static, keep, speed, k0
    )
    roll, pitch, yaw, bg0, llh0, v0, lever_ned, how = initial_state(
        c, t, f_frd, fixes, j0, k0, course_vel, f_mean, w_mean
    )
    sd = fixes.std_ned[j0]
    pos_sd = np.where(np.isfinite(sd) & (sd > 0), sd, c.gnss_sigma_m)
    bg_sd = c.init_gyro_bias_sigma_dps if w_mean is not None else c.gyro_bias_turn_on_dps
    p0, gm = initial_covariance(c, model, pos_sd, lever_ned, heading_sd_deg, bg_sd)
    n_p = 1 if method == "ekf" else int(particles or cfg.filter.particles)
    rng = np.random.default_rng(cfg.filter.seed if seed is None else seed)
    q = np.tile(q_from_euler(roll, pitch, yaw), (n_p, 1))
    vel0 = np.tile(v0, (n_p, 1))
    if n_p > 1:
        q, vel0 = heading_hypotheses(c, roll, pitch, yaw, v0, course_sd_deg, n_p, rng)
        p0[8, 8] = math.radians(c.rbpf_heading_sigma_deg) ** 2
    opts = kernel_options(cfg, c, t)
    std = fix_sigmas(c, fixes, gm, course_vel)
    res = ins_bank_run(
        np.ascontiguousarray(t, float),
        np.ascontiguousarray(w_frd, float),
        np.ascontiguousarray(f_frd, float),
        np.ascontiguousarray(static, np.bool_),
        np.ascontiguousarray(fixes.t, float),
        np.ascontiguousarray(fixes.llh, float),
        np.ascontiguousarray(fixes.vel_ned, float),
        np.ascontiguousarray(std, float),
        np.ascontiguousarray(fixes.vel_std_ned, float),
        np.ascontiguousarray(keep, np.bool_),
        q,
        vel0,
        np.tile(llh0, (n_p, 1)),
        np.zeros((n_p, 3)),
        np.tile(bg0, (n_p, 1)),
        np.zeros((n_p, 3)),
        np.zeros((n_p, 3)),
        np.zeros((n_p, 4)),
        np.tile(p0, (n_p, 1, 1)),
        np.full(n_p, -math.log(n_p)),
        model.theta(),
        opts,
        k0,
        rng,
    )
    idx, llh, vel, rpy, ba, bg, sd_out, ess, counts, tau = res
    if counts[COUNT_NONFINITE] >= 0:
        k_bad = int(counts[COUNT_NONFINITE])
        raise FilterDegeneracyError(
            f"the navigator's state turned non-finite at t = {t[k_bad]:.3f} s (IMU sample "
            f"{k_bad}): the IMU's samples there or the filter's settings cannot be navigated"
        )
    return InsSolution(
        t[idx],
        llh,
        vel,
        rpy,
        ba,
        bg,
        sd_out,
        ess,
        {
            "gnss_used": int(counts[0]),
            "gnss_rejected": int(counts[1]),
            "resamplings": int(counts[2]),
            "gate_releases": int(counts[3]),
            "covariance_floors": int(counts[COUNT_FLOORED]),
            "static_samples": int(static.sum()),
        },
        k0,
        {
            "start_s": float(t[k0]),
            "method": how,
            "initial_rpy_deg": [math.degrees(roll), math.degrees(pitch), math.degrees(yaw)],
            "initial_sigma_deg": {
                "tilt": c.init_tilt_sigma_deg,
                "heading": heading_sd_deg,
                "course_from_velocity": course_sd_deg,
            },
            "speed_at_start_mps": float(speed[j0]),
            "gnss_gm_sigma_m": gm_info,
            "imu_noise": noise_info,
            **platform_info,
            "initial_gyro_bias_dps": np.degrees(bg0).tolist(),
            "static_for_alignment": static_info,
            "particles": n_p,
            "time_offset_s": float(tau[-1]) if model.time_offset else None,
        },
        tau if model.time_offset else None,
    )


def _last_run(mask: np.ndarray) -> np.ndarray:
    """Indices of the last contiguous run of True in ``mask`` (empty if none)."""
    idx = np.nonzero(mask)[0]
    if idx.size == 0:
        return idx
    breaks = np.nonzero(np.diff(idx) > 1)[0]
    start = idx[breaks[-1] + 1] if breaks.size else idx[0]
    return np.arange(start, idx[-1] + 1)


def horizontal_error(sol: InsSolution, truth_t: np.ndarray, truth_llh: np.ndarray) -> np.ndarray:
    """Horizontal distance [m] of the solution from a truth track interpolated to its times —
    the times the states describe: with an estimated IMU time offset τ, the state the filter
    holds at its time t is the vehicle's at t + τ (``drift_m`` still picks its samples by the
    filter's own time: before the first fix after an outage was used)."""
    t_state = sol.t if sol.time_offset is None else sol.t + sol.time_offset
    lat = np.interp(t_state, truth_t, truth_llh[:, 0])
    lon = np.interp(t_state, truth_t, truth_llh[:, 1])
    r_n, r_e = radii_array(lat)
    dn = (sol.llh[:, 0] - lat) * r_n
    de = (sol.llh[:, 1] - lon) * r_e * np.cos(lat)
    return np.hypot(dn, de)


def score_outages(
    sol: InsSolution, err_h: np.ndarray, outages: list[Outage], t_first_fix: float
) -> list[dict]:
    """``drift_m`` and friends per outage (:func:`pfnav.evaluate.outages.outage_metrics`) on the
    horizontal error. A window that opens before the filter has started tests nothing: its
    figures are None and ``not_scored`` says why."""
    out = []
    for o in outages:
        if o.window(t_first_fix)[0] < sol.info["start_s"]:
            keys = ("drift_m", "error_at_start_m", "error_after_first_fix_m", "max_error_m")
            m = {"start_s": o.start_s, "length_s": o.length_s, **dict.fromkeys(keys)}
            m["recovery_s"] = None
            m["not_scored"] = f"opens before the filter starts ({sol.info['start_s']:.1f} s)"
            out.append(m)
        else:
            out.append(outage_metrics(sol.t, err_h, o, t_first_fix))
    return out


def read_logs_3d(
    cfg: PfnavConfig,
    imu_path,
    gnss_path,
    mount_yaw_deg: float | None = None,
    outages: list[Outage] | None = None,
    span: tuple[float | None, float | None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Fixes3D, dict]:
    """An IMU log and GNSS fixes for the 3-D filters: the IMU through the axis map and the
    mount into the platform frame (estimated in motion from the fixes' velocities outside
    ``outages`` — :func:`pfnav.nav.alignment.estimate_mount` — where the config or
    ``mount_yaw_deg`` does not give it), the fixes in NED, one run clock (seconds from the
    first IMU sample). ``span`` (from, to) [s from the first fix] keeps only that part of
    the logs, as if they had been cut there. Returns t, ω_frd, f_frd, fixes, info."""
    from pfnav.pipeline.read import read_inputs

    log = read_inputs(cfg, imu_path, gnss_path, outages, span)
    imu, fx, vel_ned, use, t0 = log.imu, log.fixes, log.vel_ned, log.use, log.t0
    time_info = log.time_info
    m = axis_map(cfg.imu.axes)
    f, w = imu.f_m_s2 @ m.T, imu.w_rad_s @ m.T
    yaw_cfg = cfg.imu.mount_yaw_deg if mount_yaw_deg is None else mount_yaw_deg
    try:
        (roll, pitch, yaw), yaw_info = mount_rotation(
            imu.t,
            f,
            fx.t,
            vel_ned,
            cfg.imu.mount_roll_deg,
            cfg.imu.mount_pitch_deg,
            yaw_cfg,
            use,
        )
    except ValueError as e:
        # name the file the trouble is in: the sensor's, or the fixes'
        where = imu_path if "IMU's" in str(e) else gnss_path
        raise InputError(f"{where}: {e}; set [imu] mount_roll_deg/pitch/yaw") from None
    r = rotation_rpy(roll, pitch, yaw)
    llh = np.stack([np.radians(fx.lat_deg), np.radians(fx.lon_deg), fx.h_m], axis=1)
    k = len(fx)

    def ned(a, sign_down=-1.0):
        if a is None:
            return np.full((k, 3), np.nan)
        return np.stack([a[:, 1], a[:, 0], sign_down * a[:, 2]], axis=1)

    # sigmas swap axes but keep their sign
    fixes = Fixes3D(
        fx.t - t0, llh, ned(fx.vel_enu_mps), ned(fx.std_enu_m, 1.0), ned(fx.vel_std_enu_mps, 1.0)
    )
    info = {
        "mount_rpy_deg": [float(roll), float(pitch), float(yaw)],
        "mount_estimate": yaw_info,
        "time_origin_gpst_s": t0,
        "imu_time_base": time_info,
        "input_counts": log.counts,
    }
    return imu.t - t0, w @ r.T, f @ r.T, fixes, info


# A receiver whose positions are off by SIGMA still measures its velocity from the Doppler
# shift, an order of magnitude better per second: 2 m of position error beside 0.1 m/s.
DEGRADE_VEL_PER_POS = 0.05  # m/s of velocity noise per m of position noise


def degrade_fixes(fixes: Fixes3D, sigma: float, tau: float, seed: int) -> Fixes3D:
    """A seeded, noisier copy of the fixes: ``sigma`` [m] per horizontal axis (1.5× that
    vertically), white (``tau`` ≤ 0) or Gauss–Markov with correlation time ``tau`` [s], and
    white noise of ``DEGRADE_VEL_PER_POS``·``sigma`` [m/s] on each velocity axis; the
    reported sigmas become the degradation's."""
    from pfnav.sensors.gauss_markov import simulate_gauss_markov

    rng = np.random.default_rng(seed)
    k = fixes.t.size
    scale = np.array([sigma, sigma, 1.5 * sigma])
    if tau <= 0:
        e = rng.standard_normal((k, 3)) * scale
    else:
        e = np.stack([simulate_gauss_markov(fixes.t, s, tau, rng) for s in scale], axis=1)
    r_n, r_e = radii_array(fixes.llh[:, 0])
    llh = fixes.llh.copy()
    llh[:, 0] += e[:, 0] / (r_n + llh[:, 2])
    llh[:, 1] += e[:, 1] / ((r_e + llh[:, 2]) * np.cos(llh[:, 0]))
    llh[:, 2] -= e[:, 2]
    vel_sigma = DEGRADE_VEL_PER_POS * sigma
    vel = fixes.vel_ned + vel_sigma * rng.standard_normal((k, 3))
    return Fixes3D(fixes.t, llh, vel, np.tile(scale, (k, 1)), np.full((k, 3), vel_sigma))


def degraded_config(cfg: PfnavConfig, sigma: float, tau: float) -> PfnavConfig:
    """The configuration that tells the filter what ``--gnss-degrade SIGMA[:TAU]`` did: white
    noise (``tau`` ≤ 0) or a Gauss–Markov error of that sigma and time."""
    upd = {"gnss_gm_sigma_m": 0.0} if tau <= 0 else {"gnss_gm_sigma_m": sigma, "gnss_gm_tau_s": tau}
    return cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=upd)})


def noise_settings(
    cfg: PfnavConfig, t: np.ndarray, w_frd: np.ndarray, f_frd: np.ndarray
) -> tuple[PfnavConfig, dict]:
    """The accelerometer and gyro noise densities the filter assumes: the config's where it
    sets them, else what the log shows (:func:`pfnav.sensors.noise.white_noise_density`: the
    sensor's white noise with the platform's vibration, which a datasheet does not know)."""
    from pfnav.sensors.noise import white_noise_density

    c = cfg.strapdown
    info, upd = {}, {}
    for name, x, unit in (
        ("acc_noise_density", f_frd, 1.0),
        ("gyro_noise_density_dps", w_frd, math.degrees(1.0)),
    ):
        if name in c.model_fields_set:
            info[name] = {"value": getattr(c, name), "source": "config"}
            continue
        q = white_noise_density(t, x) * unit
        if not (np.isfinite(q) and q > 0):
            info[name] = {"value": getattr(c, name), "source": "default (log too short)"}
            continue
        upd[name] = q
        info[name] = {"value": q, "source": "estimated from the log"}
    if upd:
        cfg = cfg.model_copy(update={"strapdown": c.model_copy(update=upd)})
    return cfg, info


def gnss_error_settings(cfg: PfnavConfig, fixes: Fixes3D) -> tuple[PfnavConfig, dict]:
    """The slow (Gauss–Markov) GNSS error the filter carries: the configured sigma, but never
    more than the fixes' own reported horizontal sigma (median) — a receiver that says 1 cm
    has no metre-level wander to carry, and a 2 m state on RTK fixes lets the track float."""
    gm = cfg.strapdown.gnss_gm_sigma_m
    sd = fixes.std_ned[:, :2]
    reported = float(np.nanmedian(sd)) if np.isfinite(sd).any() else None
    info = {"configured": gm, "used": gm, "reported_median_m": reported}
    if reported is not None and 0.0 < reported < gm:
        info["used"] = reported
        info["why"] = "capped at the fixes' reported sigma"
        upd = {"gnss_gm_sigma_m": reported}
        cfg = cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=upd)})
    return cfg, info


def summary_3d(
    cfg: PfnavConfig,
    sol: InsSolution,
    info: dict,
    method: str,
    paths: dict,
    runtime: float,
    duration: float,
    degrade: dict | None,
) -> dict:
    """The run's ``summary.json`` before scoring: settings, inputs, the start, the counts."""
    return {
        "model": "strapdown",
        "filter": method,
        "states": StrapdownModel.from_config(cfg.strapdown).n_states,
        "imu_time_offset_s": {
            "configured": cfg.imu.time_offset_s,
            "estimated_residual": sol.info["time_offset_s"],
        },
        "aiding": {
            "nhc": cfg.strapdown.nhc,
            "zupt": cfg.strapdown.zupt,
            "gnss_velocity": cfg.strapdown.gnss_velocity,
        },
        "inputs": {k: None if v is None else str(v) for k, v in paths.items()},
        "particles": sol.info["particles"],
        "runtime_s": runtime,
        "real_time_factor": float(duration / max(runtime, 1e-9)),
        "counts": sol.counts,
        "alignment": sol.info,
        "mount_rpy_deg": info["mount_rpy_deg"],
        "mount_estimate": info["mount_estimate"],
        "gnss_gm_sigma_m": sol.info["gnss_gm_sigma_m"],
        "imu_noise": sol.info["imu_noise"],
        "imu_time_base": info["imu_time_base"],
        "input_counts": info["input_counts"],
        "time_origin_gpst_s": info["time_origin_gpst_s"],
        "gnss_degrade": degrade,
    }


def score_3d(
    sol: InsSolution, truth_path, t0: float, outages: list[Outage], t_first: float
) -> tuple[np.ndarray, dict]:
    """The horizontal error [m] of the solution against ``truth_path``'s fixes (any format,
    GPST; ``t0`` the run's origin) and the scores: RMS after the start and per outage."""
    from pfnav.io.fixes import read_fixes

    tf = read_fixes(truth_path, "auto")
    truth_llh = np.stack([np.radians(tf.lat_deg), np.radians(tf.lon_deg), tf.h_m], axis=1)
    err_h = horizontal_error(sol, tf.t - t0, truth_llh)
    ok = sol.t >= sol.info["start_s"]
    return err_h, {
        "rms_horizontal_error_m": float(np.sqrt(np.mean(err_h[ok] ** 2))),
        "outages": score_outages(sol, err_h, outages, t_first),
    }


def solution_columns_3d(sol: InsSolution, origin: tuple, t0: float) -> dict[str, np.ndarray]:
    """The solution table: run time and GPST [s], geodetic and ENU position about ``origin``
    (lat, lon [deg], h [m]) with sigmas, NED velocity, attitude [deg], biases, ESS."""
    import pymap3d

    lat_deg, lon_deg = np.degrees(sol.llh[:, 0]), np.degrees(sol.llh[:, 1])
    e, n_, u = pymap3d.geodetic2enu(lat_deg, lon_deg, sol.llh[:, 2], *origin)
    sd = sol.std
    cols = {
        "t": sol.t,
        "t_gpst": sol.t + t0,
        "lat": lat_deg,
        "lon": lon_deg,
        "h": sol.llh[:, 2],
        "e": e,
        "n": n_,
        "u": u,
        "e_std": sd[:, 1],
        "n_std": sd[:, 0],
        "u_std": sd[:, 2],
    }
    for j, a in enumerate("ned"):
        cols[f"vel_{a}"] = sol.vel_ned[:, j]
        cols[f"vel_{a}_std"] = sd[:, 3 + j]
    for j, a in enumerate(("roll", "pitch", "yaw")):
        cols[a] = np.degrees(sol.rpy[:, j])
    # ψ is the NED attitude error; its down component is the heading's, the level ones the tilt's
    cols["tilt_n_std"] = np.degrees(sd[:, 6])
    cols["tilt_e_std"] = np.degrees(sd[:, 7])
    cols["yaw_std"] = np.degrees(sd[:, 8])
    for j, a in enumerate("xyz"):
        cols[f"ba_{a}"] = sol.bias_acc[:, j]
        cols[f"ba_{a}_std"] = sd[:, 9 + j]
    for j, a in enumerate("xyz"):
        cols[f"bg_{a}_dps"] = np.degrees(sol.bias_gyro[:, j])
        cols[f"bg_{a}_std_dps"] = np.degrees(sd[:, 12 + j])
    if sol.info["time_offset_s"] is not None:
        cols["imu_time_offset_s"] = sol.time_offset
    cols["ess"] = sol.ess
    return cols


def write_outputs_3d(
    out: Path,
    cols: dict,
    sol: InsSolution,
    fixes: Fixes3D,
    fed: Fixes3D,
    origin: tuple,
    t0: float,
    windows: list[tuple[float, float]],
    err_h: np.ndarray | None,
    method: str,
    figures: bool,
) -> None:
    """solution.csv/.parquet/.pos, track.geojson/.kml (fixes, solution, outages) and the
    figures; ``windows`` in the run's clock, whose origin is GPST ``t0`` [s]."""
    from pfnav.io.tables import write_csv
    from pfnav.io.writers import (
        track_layers,
        write_geojson,
        write_kml,
        write_parquet,
        write_rtklib_pos,
    )

    sd = sol.std
    write_csv(out / "solution.csv", cols)
    write_parquet(out / "solution.parquet", cols)
    vel_enu = sol.vel_ned[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
    write_rtklib_pos(
        out / "solution.pos",
        cols["t_gpst"],
        cols["lat"],
        cols["lon"],
        cols["h"],
        np.stack([sd[:, 1], sd[:, 0], sd[:, 2]], axis=1),
        vel_enu_mps=vel_enu,
        vel_std_enu_mps=np.stack([sd[:, 4], sd[:, 3], sd[:, 5]], axis=1),
        mode=f"strapdown INS/GNSS, {method}",
    )
    layers = track_layers(
        np.degrees(fixes.llh[:, 0]),
        np.degrees(fixes.llh[:, 1]),
        cols["t_gpst"],
        cols["lat"],
        cols["lon"],
        [(a + t0, b + t0) for a, b in windows],
    )
    write_geojson(out / "track.geojson", layers)
    write_kml(out / "track.kml", layers)
    if figures:
        import pymap3d

        from pfnav.report.figures3d import write_figures_3d

        fe, fn, _ = pymap3d.geodetic2enu(
            np.degrees(fed.llh[:, 0]), np.degrees(fed.llh[:, 1]), fed.llh[:, 2], *origin
        )
        write_figures_3d(
            out / "figures",
            sol.t,
            np.stack([cols["e"], cols["n"]], axis=1),
            np.stack([fe, fn], axis=1),
            windows,
            err_h,
            np.hypot(sd[:, 0], sd[:, 1]),
            sol.bias_acc,
            sd[:, 9:12],
            np.degrees(sol.bias_gyro),
            np.degrees(sd[:, 12:15]),
        )


def run_logs_3d(
    cfg: PfnavConfig,
    imu_path,
    gnss_path,
    out_dir,
    method: str,
    truth_path=None,
    outages: list[Outage] | None = None,
    degrade_spec: tuple[float, float] | None = None,
    degrade_seed: int = 0,
    figures: bool = True,
    span: tuple[float | None, float | None] | None = None,
) -> dict:
    """``pfnav run --model strapdown``: read, align, fuse, score against ``truth_path`` (any
    GNSS format) and write the solution, summary, track and figures. Returns the summary."""
    import time

    from pfnav.io.tables import write_json

    if method not in ("ekf", "rbpf"):
        raise InputError(f"--model strapdown runs --filter ekf or rbpf, not {method!r}")
    outages = outages or []
    # read
    t, w, f, fixes, info = read_logs_3d(cfg, imu_path, gnss_path, None, outages, span)
    fed, degrade = fixes, None
    if degrade_spec is not None:
        fed = degrade_fixes(fixes, degrade_spec[0], degrade_spec[1], degrade_seed)
        cfg = degraded_config(cfg, *degrade_spec)
        degrade = {"sigma_m": degrade_spec[0], "tau_s": degrade_spec[1], "seed": degrade_seed}
    # start and filter
    tic = time.perf_counter()
    sol = run_ins(cfg, t, w, f, fed, method, outages)
    runtime = time.perf_counter() - tic
    paths = {"imu": imu_path, "gnss": gnss_path, "truth": truth_path}
    summary = summary_3d(cfg, sol, info, method, paths, runtime, float(t[-1] - t[0]), degrade)
    # score
    t0, t_first = info["time_origin_gpst_s"], float(fixes.t[0])
    err_h = None
    if truth_path is not None:
        err_h, scores = score_3d(sol, truth_path, t0, outages, t_first)
        summary.update(scores)
    # solution and write
    origin = tuple(float(v) for v in (*np.degrees(fixes.llh[0, :2]), fixes.llh[0, 2]))
    cols = solution_columns_3d(sol, origin, t0)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    windows = [o.window(t_first) for o in outages]
    write_outputs_3d(out, cols, sol, fixes, fed, origin, t0, windows, err_h, method, figures)
    write_json(out / "summary.json", summary)
    return summary
