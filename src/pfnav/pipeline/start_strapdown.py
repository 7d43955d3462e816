"""The strapdown model's front end (the start stage of ``--model strapdown``).

The IMU reaches the filter in the vehicle frame (FRD): through the axis map and the mount
(estimated in motion from the fixes' velocities outside the windows where the config does
not give it). Alignment, from the data:

- standstill is detected from the IMU (moving standard deviations of |f| and |ω| below the
  configured thresholds);
- roll and pitch from the mean specific force of the last standstill before the start, the
  gyro biases' initial values from its mean rate (minus the Earth's rate); without one, the
  tilt from the specific force against the GNSS acceleration;
- the filter starts at the first fix whose speed reaches ``align_speed_mps``: position and
  velocity from that fix (antenna minus lever arm), heading from its course (the vehicle moves
  along its forward axis).

The EKF is the kernel with one navigator; the RBPF spreads its particles' initial headings
(``rbpf_heading_spread_deg``) around the course. :func:`start_ins` returns everything the
kernel takes (:class:`InsStart`); :mod:`pfnav.pipeline.filtering` runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pfnav.config import PEDESTRIAN_LEVER_SIGMA_M, PfnavConfig, StrapdownConfig
from pfnav.evaluate.outages import Outage, apply_outages
from pfnav.filters.ins import (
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
    OPT_ROUGH_KERNEL,
    OPT_ROUGH_SHRINK,
    OPT_ROUGHEN,
    OPT_ZUPT,
    OPT_ZUPT_EVERY,
    OPT_ZUPT_MAX_SPEED,
)
from pfnav.filters.particle import ParticleFilterSettings
from pfnav.filters.resampling import RESAMPLER_CODES
from pfnav.gnss.ranges import RangeMeasurements, clock_noise, start_clock
from pfnav.io.tables import InputError
from pfnav.models.strapdown import AUX_CLK, N_AUX, StrapdownModel
from pfnav.nav.alignment import detect_platform, mount_rotation
from pfnav.nav.earth import OMEGA_IE, radii_array
from pfnav.nav.frames import axis_map, geodetic_to_enu, rotation_rpy, static_mask
from pfnav.nav.mechanization import q_from_euler, q_from_euler_array, q_to_dcm
from pfnav.pipeline.read import asked_method, read_inputs
from pfnav.pipeline.resources import check_particle_memory
from pfnav.pipeline.types import Fixes3D, GnssDegrade, Log, RunRequest


def sensor_frames(
    cfg: PfnavConfig, log: Log, mount_yaw_deg: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Fixes3D, dict]:
    """A sensor log for the 3-D filters: the IMU through the axis map and the mount into the
    platform frame (:func:`pfnav.nav.alignment.mount_rotation`, from the fixes outside the
    windows, where the config or ``mount_yaw_deg`` does not give it), the fixes in NED, on
    the run clock (s from the first IMU sample). Returns t, ω_frd, f_frd, fixes, info."""
    if log.along is not None:
        raise InputError(
            f"{log.along.imu_path}: pfnav's along-track CSV has one axis and no gyro: run it "
            "with --model along-track"
        )
    imu, fx, vel_ned, use, t0 = log.imu, log.fixes, log.vel_ned, log.use, log.t0
    m = axis_map(cfg.imu.axes)
    f, w = imu.f_m_s2 @ m.T, imu.w_rad_s @ m.T
    yaw_cfg = cfg.imu.mount_yaw_deg if mount_yaw_deg is None else mount_yaw_deg
    try:
        # the velocities at the time they describe
        (roll, pitch, yaw), yaw_info = mount_rotation(
            imu.t, f, fx.t - log.vel_lag_s, vel_ned, cfg.imu.mount_roll_deg,
            cfg.imu.mount_pitch_deg, yaw_cfg, use,
        )  # fmt: skip
    except ValueError as e:
        # name the file the trouble is in: the sensor's, or the fixes'
        where = (imu.source if "IMU's" in str(e) else fx.source) or "the log"
        raise InputError(f"{where}: {e}; set [imu] mount_roll_deg/pitch/yaw") from None
    r = rotation_rpy(roll, pitch, yaw)
    info = {
        "mount_rpy_deg": [float(roll), float(pitch), float(yaw)],
        "mount_estimate": yaw_info,
        "time_origin_gpst_s": t0,
        "imu_time_base": log.time_info,
    }
    fixes = fixes_ned(fx, t0)
    info["gnss_vertical_velocity"] = (
        "not measured: 0 in every fix (a speed and a course), taken with a sigma of "
        f"{NO_AXIS_SIGMA_MPS:g} m/s"
        if np.any(fixes.vel_std_ned[:, 2] == NO_AXIS_SIGMA_MPS)
        else "measured"
    )
    return imu.t - t0, w @ r.T, f @ r.T, replace(fixes, vel_lag_s=log.vel_lag_s), info


# the σ [m/s] of a velocity axis the receiver did not measure: information nil beside any
# other (the filters take three axes or none)
NO_AXIS_SIGMA_MPS = 1.0e3
FLAT_MIN_FIXES = 20  # fewer rows than this can be level by chance


def flat_vertical_velocity(fx) -> bool:
    """Whether the fixes' vertical velocity is no measurement: exactly 0 in every row that
    has a velocity (at least :data:`FLAT_MIN_FIXES`) — a receiver that gives a speed and a
    course (NMEA RMC, a u-blox's gSpeed/headMot) has none, and a file that writes 0 with a
    sigma would hold the vehicle level on any grade (the simulated highway of #23: 0.61 m at
    the fixes against 0.20 m with its Doppler's vertical). A Doppler vertical is never 0 to
    the last digit fix after fix, even standing still."""
    v = fx.vel_enu_mps
    if v is None:
        return False
    v = v[np.isfinite(v).all(axis=1)]
    # a velocity that is 0 on every axis is a receiver holding a standstill (or none at
    # all), not a speed and a course
    return (
        v.shape[0] >= FLAT_MIN_FIXES
        and bool(np.all(v[:, 2] == 0.0))
        and bool(np.any(v[:, :2] != 0.0))
    )


def fixes_ned(fx, t0: float, flat: bool | None = None) -> Fixes3D:
    """GNSS fixes (:class:`pfnav.io.records.GnssFixes`) on the run clock, llh in radians,
    velocities and sigmas in NED; a vertical velocity that is no measurement
    (:func:`flat_vertical_velocity`, or ``flat`` where a stream's first seconds decided it)
    gets the σ :data:`NO_AXIS_SIGMA_MPS`."""
    llh = np.stack([np.radians(fx.lat_deg), np.radians(fx.lon_deg), fx.h_m], axis=1)
    k = len(fx)

    def ned(a, sign_down=-1.0):
        if a is None:
            return np.full((k, 3), np.nan)
        return np.stack([a[:, 1], a[:, 0], sign_down * a[:, 2]], axis=1)

    # sigmas swap axes but keep their sign
    vel_std = ned(fx.vel_std_enu_mps, 1.0)
    if flat_vertical_velocity(fx) if flat is None else flat:
        vel_std[:, 2] = NO_AXIS_SIGMA_MPS
    return Fixes3D(fx.t - t0, llh, ned(fx.vel_enu_mps), ned(fx.std_enu_m, 1.0), vel_std)


def read_logs_3d(
    cfg: PfnavConfig,
    imu_path: str | Path,
    gnss_path: str | Path,
    mount_yaw_deg: float | None = None,
    outages: list[Outage] | None = None,
    span: tuple[float | None, float | None] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Fixes3D, dict]:
    """Read a sensor log and its fixes (:func:`pfnav.pipeline.read.read_inputs`) into the 3-D
    filters' frames (:func:`sensor_frames`); ``span`` (from, to) [s from the first IMU sample] keeps
    only that part of the logs, as if they had been cut there."""
    log = read_inputs(cfg, imu_path, gnss_path, outages, span)
    return sensor_frames(cfg, log, mount_yaw_deg)


STRAPDOWN_METHODS = ("ekf", "rbpf")


def strapdown_method(cfg: PfnavConfig, req: RunRequest) -> tuple[str, str]:
    """The 3-D filter a run takes and why: ``--filter``, else ``[filter] method`` when the
    configuration sets it (:func:`~pfnav.pipeline.read.asked_method`), else one error-state
    EKF (``ekf``); ``rbpf`` is the bank of EKFs.

    Raises
    ------
    InputError
        A filter the 3-D model does not have (the along-track model's ``pf``, ``ukf``)."""
    method, how = asked_method(cfg, req)
    if method is None:
        return "ekf", "the default: one error-state EKF"
    if method not in STRAPDOWN_METHODS:
        raise InputError(f"--model strapdown runs --filter ekf or rbpf, not {method!r} ({how})")
    return method, how


@dataclass
class InsStart:
    """Everything the 3-D kernel takes (:func:`pfnav.filters.ins.ins_bank_run`): the IMU on
    the run clock [s] (rad/s, m/s², FRD) and its standstill mask, the fixes with the white σ
    the filter gives them and the mask of those outside the windows, the navigators' initial
    states and covariances, log-weights, the model's parameter vector, the kernel's options,
    the IMU sample to start at, the random generator, and how the start was found."""

    t: np.ndarray
    w_frd: np.ndarray
    f_frd: np.ndarray
    static: np.ndarray
    fixes: Fixes3D
    fix_std_ned: np.ndarray
    keep: np.ndarray
    q: np.ndarray
    vel_ned: np.ndarray
    llh: np.ndarray
    bias_gyro: np.ndarray
    p0: np.ndarray
    log_w: np.ndarray
    theta: np.ndarray
    opts: np.ndarray
    k0: int
    rng: np.random.Generator
    time_offset_state: bool
    info: dict
    # tightly coupled: the satellites' measurements (run clock) and each navigator's start
    # extras (pfnav.models.strapdown.AUX_*: the receiver clock); None: loose, zeros
    ranges: RangeMeasurements | None = None
    aux0: np.ndarray | None = None
    # the strapdown settings the log implied and the slow GNSS error's σ per NED axis [m]
    # (what a stream's later fixes are given their white σ with: fix_sigmas)
    settings: StrapdownConfig | None = None
    fix_gm: np.ndarray | None = None


def start_ins(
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
    ranges: RangeMeasurements | None = None,
    t_first_fix: float | None = None,
    mount_yaw_sigma_deg: float = 0.0,
) -> InsStart:
    """The start of the EKF (``method="ekf"``: one navigator) or the RBPF (``"rbpf"``) over a
    log: the settings the log implies, the start fix, the alignment and the priors.
    ``ranges`` (on the run clock): tightly coupled — the satellites' measurements are the
    filter's aiding, the fixes (their single-point solutions) only its start; the receiver
    clock joins the state, and no Gauss–Markov error of the fixes is carried.
    ``t_first_fix`` [s, run clock]: the outage windows' origin (default: the first fix).
    ``mount_yaw_sigma_deg``: the estimated mount's yaw doubt, carried by the sideways
    constraint (a causal start's, decided from its first seconds; a run over a whole log
    takes its mount as known: its σ, 0.6° on drive0708, is left out — an approximation)."""
    keep = apply_outages(fixes.t, outages or [], float(t[-1]), t_first_fix)
    if ranges is not None:
        # the IMU's clock against the receiver's is known from the fixes only to
        # time_offset_sigma_s (the single-point velocities read it to ~10 ms): where a
        # loose filter widens each fix by v·σ_τ (fix_sigmas), a tight one carries the offset
        # as a state, which the satellites' ranges and rates read in every turn and speed
        # change (taken as known, a 10 ms error left a 10 m/s drive 8 cm behind its σ of 3)
        cfg = cfg.model_copy(
            update={
                "strapdown": cfg.strapdown.model_copy(
                    update={"gnss_gm_sigma_m": 0.0, "estimate_time_offset": True}
                )
            }
        )
        gm_info = {"used": 0.0, "why": "tightly coupled: the fixes are not the aiding"}
    else:
        cfg, gm_info = gnss_error_settings(cfg, fixes, keep)
    cfg, noise_info = noise_settings(cfg, t, w_frd, f_frd)
    c = cfg.strapdown
    speed, vel_sd, course_vel = fix_velocities(cfg, fixes)
    if static is None:
        static = detect_static(t, w_frd, f_frd, c, fixes, speed, vel_sd, keep)
    c, platform_info = platform_settings(c, speed)
    lever = c.lever_arm()
    if lever["sigma_m"] > 0:
        # an arm not given is an offset of the fixes that turns with the heading: slow, like
        # the receiver's own wander, so the Gauss–Markov state carries it (as white noise the
        # filter averaged it away over a few fixes: a 1 m arm left 2 % of a simulated drive
        # inside its 95 % region). Its share of the velocities, ω × l, is not added: as white
        # noise it weakened the velocity aiding in drive0708's tight turns (a window 3.5 ->
        # 7.3 m) and added no coverage on the simulated 1 m arm
        # (tests/test_lever_arm_default.py)
        gm_lever = math.hypot(c.gnss_gm_sigma_m, lever["sigma_m"]) if ranges is None else 0.0
        # (tightly coupled, the lever arm's doubt is not carried: a known limitation, #24)
        doubt = "with the lever arm's doubt" if ranges is None else None
        why = "; ".join(x for x in (gm_info.get("why"), doubt) if x)
        gm_info = {**gm_info, "used": gm_lever, "lever_arm_sigma_m": lever["sigma_m"], "why": why}
        c = c.model_copy(update={"gnss_gm_sigma_m": gm_lever})
    model = replace(
        StrapdownModel.from_config(c),
        gnss_vel_lag_s=fixes.vel_lag_s,
        nhc_mount_yaw_sigma_rad=math.radians(mount_yaw_sigma_deg),
    )
    clock_info = None
    if ranges is not None:
        t_origin = float(fixes.t[0]) if t_first_fix is None else t_first_fix
        epochs_kept = apply_outages(ranges.t, outages or [], float(t[-1]), t_origin)
        psd, clock_info = clock_noise(ranges, epochs_kept)
        model = replace(
            model,
            gnss_vel_lag_s=0.0,
            clock_systems=len(ranges.systems),
            clock_drift_psd=psd,
        )
    if platform_info["platform"] == "pedestrian" and c.nhc:
        sway, point, sway_info = walking_sway(c, t, w_frd, fixes, keep, speed)
        platform_info["sideways_constraint"] = sway_info
        # the sideways row's point is a turn's, not a rigid body's: the vertical row keeps
        # the sensor's own (a step's bob is not a rear axle's)
        model = replace(
            model,
            nhc_sigma_y_mps=sway,
            nhc_lever_arm_frd_m=tuple(point),
            nhc_vertical_lever_frd_m=(0.0, 0.0, 0.0),
        )
    j0, k0, course_sd_deg, heading_sd_deg = choose_start(c, t, fixes, static, keep, speed, vel_sd)
    f_mean, w_mean, static_info = standstill_before(
        c, t, w_frd, f_frd, fixes, static, keep, speed, k0, vel_sd
    )
    moving = keep & np.isfinite(speed) & (speed > c.align_speed_mps)
    roll, pitch, yaw, bg0, llh0, v0, lever_ned, how, tilt_sd = initial_state(
        c, t, f_frd, fixes, j0, k0, course_vel, f_mean, w_mean, moving
    )
    if tilt_sd is not None and tilt_sd > c.init_tilt_sigma_deg:
        # the motion tells the tilt no better than this: the prior says so
        c = c.model_copy(update={"init_tilt_sigma_deg": tilt_sd})
    sd = fixes.std_ned[j0]
    pos_sd = np.where(np.isfinite(sd) & (sd > 0), sd, c.gnss_sigma_m)
    bg_sd = c.init_gyro_bias_sigma_dps if w_mean is not None else c.gyro_bias_turn_on_dps
    p0, gm = initial_covariance(c, model, pos_sd, lever_ned, heading_sd_deg, bg_sd)
    n_p = 1 if method == "ekf" else int(particles or cfg.filter.particles)
    # each navigator's covariance three times over (its own, the update's, the resampled
    # copy) and its nominal state
    check_particle_memory(n_p, 3 * 8.0 * p0.shape[0] ** 2 + 1024, "strapdown RBPF")
    rng = np.random.default_rng(cfg.filter.seed if seed is None else seed)
    q = np.tile(q_from_euler(roll, pitch, yaw), (n_p, 1))
    vel0 = np.tile(v0, (n_p, 1))
    if n_p > 1:
        q, vel0 = heading_hypotheses(c, roll, pitch, yaw, v0, course_sd_deg, n_p, rng)
        p0[8, 8] = math.radians(c.rbpf_heading_sigma_deg) ** 2
    info = {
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
        "lever_arm": lever,
    }
    aux0 = np.zeros((n_p, N_AUX))
    if ranges is not None:
        aux0[:, AUX_CLK : AUX_CLK + len(ranges.systems) + 1] = start_clock(ranges, float(t[k0]))
        info["receiver_clock"] = clock_info | {
            "jumps": ranges.info.get("clock_jumps", []),
            "systems": list(ranges.systems),
            "at_start_m": aux0[0, AUX_CLK : AUX_CLK + len(ranges.systems)].tolist(),
            "drift_at_start_mps": float(aux0[0, AUX_CLK + len(ranges.systems)]),
        }
    return InsStart(
        t, w_frd, f_frd, static, fixes, fix_sigmas(c, fixes, gm, course_vel), keep, q, vel0,
        np.tile(llh0, (n_p, 1)), np.tile(bg0, (n_p, 1)), np.tile(p0, (n_p, 1, 1)),
        np.full(n_p, -math.log(n_p)), model.theta(), kernel_options(cfg, c, t), k0, rng,
        model.time_offset, info, ranges, aux0, c, gm,
    )  # fmt: skip


def detect_static(
    t: np.ndarray,
    w_frd: np.ndarray,
    f_frd: np.ndarray,
    c: StrapdownConfig,
    fixes: Fixes3D | None = None,
    speed: np.ndarray | None = None,
    vel_sd: np.ndarray | None = None,
    keep: np.ndarray | None = None,
) -> np.ndarray:
    """Standstill samples: where the IMU is quiet (see the module notes) and, near a fix
    that may be used (``keep``; within a second or two fix intervals), the fix does not
    say it moves — its horizontal ``speed`` [m/s] is not above ``align_static_speed_mps``
    by three of its sigmas ``vel_sd`` [m/s]. A smooth cruise on a straight road is as quiet
    as a standstill to a good IMU (a third of a simulated drive's moving time): taken for
    one, it levels the start on a cruise and tells the zero-velocity update that a car at
    8 m/s stands. Away from the fixes (an outage) the IMU alone decides."""
    static = static_mask(
        t, f_frd, w_frd, c.static_window_s, c.static_acc_std, math.radians(c.static_gyro_std_dps)
    )
    if fixes is None or speed is None:
        return static
    ok = np.isfinite(speed) & (np.ones(speed.size, bool) if keep is None else keep)
    if ok.sum() < 2:
        return static
    tf = fixes.t[ok]
    sd = np.zeros(tf.size) if vel_sd is None else np.nan_to_num(vel_sd[ok])
    moving = speed[ok] - 3.0 * sd > c.align_static_speed_mps
    j = np.clip(np.searchsorted(tf, t), 1, tf.size - 1)
    near = np.where(np.abs(t - tf[j - 1]) <= np.abs(t - tf[j]), j - 1, j)
    reach = max(1.0, 2.0 * float(np.median(np.diff(tf))))
    return static & ~((np.abs(t - tf[near]) <= reach) & moving[near])


def platform_settings(c: StrapdownConfig, speed: np.ndarray) -> tuple[StrapdownConfig, dict]:
    """The strapdown settings for the platform (``c.platform``, or told from the fixes'
    speeds — :func:`pfnav.nav.alignment.detect_platform`) and how it was found.

    A vehicle keeps the non-holonomic constraint as configured. A walker carries the sensor
    facing roughly where they go, but a hand sways and the steps bob: no rigid constraint,
    only the sensor's sideways and vertical velocity near zero with ``walking_sigma_mps``
    (from walking pace up, no lever arm to a rear axle; its sigma still grows with the yaw
    rate by ``nhc_turn_sigma_m``: in a tight turn the hand swings the sensor across the path),
    and a wider initial heading (the sensor's yaw to the walking direction wanders by several
    degrees); a lever arm not given is doubted by ``PEDESTRIAN_LEVER_SIGMA_M`` (unless
    ``lever_arm_sigma_m`` is set)."""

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
        if "lever_arm_sigma_m" not in c.model_fields_set:
            # a walker carries the receiver and the IMU in one hand or one device
            c = c.model_copy(update={"lever_arm_sigma_m": PEDESTRIAN_LEVER_SIGMA_M})
    return c, {"platform": platform, "how": why}


def walking_sway(
    c: StrapdownConfig,
    t: np.ndarray,
    w_frd: np.ndarray,
    fixes: Fixes3D,
    keep: np.ndarray,
    speed: np.ndarray,
) -> tuple[float, np.ndarray, dict]:
    """A carried sensor's sideways constraint, read from the moving fixes outside the
    windows (:func:`pfnav.sensors.noise.sway_sigma`): the sigma [m/s] at its update rate
    (``walking_sigma_mps``, or where the log shows a wider sway, the sway's) and the point
    it holds at (FRD from the IMU [m]: behind the hand by its lead in turns; none where the
    log cannot tell), and how they were found. The vertical row keeps ``walking_sigma_mps``
    (a step's bob, which the fixes' course cannot show)."""
    from pfnav.sensors.noise import sway_sigma

    dt_imu = float(np.median(np.diff(t)))
    dt = max(1, round(1.0 / (dt_imu * c.nhc_rate_hz))) * dt_imu
    moving = keep & np.isfinite(speed) & (speed > c.align_speed_mps)
    read, lever_x, info = sway_sigma(
        t, w_frd[:, 2], fixes.t - fixes.vel_lag_s, fixes.vel_ned[:, :2], moving, dt
    )
    used = c.walking_sigma_mps
    lever = np.zeros(3)
    if math.isfinite(read):
        lever[0] = lever_x
        if read > used:
            used = read
    info |= {
        "sigma_mps": used,
        "sigma_source": "the log's sway" if used > c.walking_sigma_mps else "walking_sigma_mps",
        "lever_frd_m": lever.tolist(),
        "update_interval_s": dt,
    }
    return used, lever, info


def motion_tilt_spreads(
    t: np.ndarray, f_frd: np.ndarray, fixes: Fixes3D, vel_ned: np.ndarray, use: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """What the log says of a tilt read in motion, per platform axis (forward, right) [m/s²],
    over the moving fixes ``use``: the robust spread of the IMU's horizontal specific force
    (both series averaged over a second), which bounds the platform's tilt times g (its
    acceleration and its tilt together make that spread), and the robust spread of the
    IMU's against the GNSS's (:func:`pfnav.nav.alignment.platform_specific_force`): the
    error of the GNSS acceleration the tilt is read against. None with fewer than 20 fixes.
    Positions alone, 2 m of wander: 0.6 m/s² of error (3.6° of tilt) on a cruise whose IMU
    spreads by 0.03–0.09 m/s²; with velocities 0.1 m/s²."""
    from scipy.ndimage import uniform_filter1d

    from pfnav.nav.alignment import platform_specific_force

    if use.sum() < 20:
        return None
    n_imu = max(1, int(round(0.25 / float(np.median(np.diff(t))))))
    f_s = np.stack(
        [np.interp(fixes.t, t, uniform_filter1d(f_frd[:, j], n_imu)) for j in range(2)], axis=1
    )
    f_p = platform_specific_force(fixes.t, vel_ned)[:, :2]
    n_g = max(1, int(round(1.0 / float(np.median(np.diff(fixes.t))))))
    f_s, f_p = (uniform_filter1d(x, n_g, axis=0)[use] for x in (f_s, f_p))

    def spread(x):
        return 1.4826 * np.median(np.abs(x - np.median(x, axis=0)), axis=0)

    if not np.isfinite(f_p).all():
        return None
    return spread(f_s), spread(f_p - f_s)


def _tilt_in_motion(
    f_frd: np.ndarray,
    t: np.ndarray,
    k0: int,
    fixes: Fixes3D,
    j0: int,
    vel_ned: np.ndarray,
    spreads: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[float, float, float | None]:
    """Roll and pitch [rad] of the platform at ``t[k0]`` while it moves, and their sigma
    [rad] (None without ``spreads``): its specific force (averaged over a second) against
    what the GNSS acceleration says it must be there, f_n = a_n − g_n, seen in the level
    frame turned to the course. Levelling on f alone would read a 1 m/s² acceleration as 6°
    of tilt; but the GNSS acceleration has its own error (``spreads``,
    :func:`motion_tilt_spreads`): per axis, the tilt read (g·θ, error σ_a) is combined with a
    prior N(0, σ_f²) — the platform frame is level on average (the mount makes it so) and
    its tilt moves the IMU's force no more than the IMU's force spreads — so that fixes
    that cannot tell the acceleration do not tilt the start by their noise."""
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
    roll, pitch = rb - rh, pb - ph
    if spreads is None:
        return roll, pitch, None
    prior, err = (np.maximum(x, 1e-6) for x in spreads)
    k = prior**2 / (prior**2 + err**2)  # forward (pitch), right (roll)
    sd = float(np.max(np.sqrt(k) * err)) / 9.80665
    return roll * float(k[1]), pitch * float(k[0]), sd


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


def _last_run(mask: np.ndarray) -> np.ndarray:
    """Indices of the last contiguous run of True in ``mask`` (empty if none)."""
    idx = np.nonzero(mask)[0]
    if idx.size == 0:
        return idx
    breaks = np.nonzero(np.diff(idx) > 1)[0]
    start = idx[breaks[-1] + 1] if breaks.size else idx[0]
    return np.arange(start, idx[-1] + 1)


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
    vel_sd: np.ndarray | None = None,
) -> tuple[np.ndarray | None, np.ndarray | None, dict | None]:
    """The median specific force [m/s²] and rate [rad/s] (FRD) of the last standstill before
    IMU sample ``k0``, and where it was; Nones without one. A standstill is where the fixes
    say the vehicle stood and the IMU agrees: the IMU alone takes a slow creep, or a smooth
    cruise, for one, and one bad second of "static" sets the gyro bias wrong. The fixes'
    ``speed`` [m/s] is theirs, reported or — positions alone — their smoothed track's
    (:func:`fix_velocities`), with its sigma ``vel_sd`` [m/s] (default: the reported)."""
    slow = np.ones(k0, bool)
    ok = keep & np.isfinite(speed)
    if ok.sum() >= 2:
        # a receiver's speed at rest is its velocity noise: allow three of its sigmas
        vsd = vel_sd
        if vsd is None:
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


CLOCK_DRIFT_PRIOR_SIGMA_MPS = 0.5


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
    gm = np.array([1.0, 1.0, c.gnss_gm_vertical_factor]) * c.gnss_gm_sigma_m
    # the first fix's error is e + white, with the white part as fix_sigmas takes it (what
    # the reported sigma leaves above e's, at least the floor): a reported sigma below e's (an
    # RTK fix, 2 cm, under e's 5 cm vertical) had made the block [[σ², −e²], [−e², e²]]
    # indefinite, and the covariance repair fired on the prior itself
    if c.gnss_gm_sigma_m > 0:
        white = np.maximum(np.sqrt(np.clip(pos_sd**2 - gm**2, 0.0, None)), c.gnss_sigma_floor_m)
        pos_var = gm**2 + white**2
    else:
        pos_var = pos_sd**2
    diag = np.concatenate(
        [
            pos_var + np.sum(lever_ned**2) * 0.01,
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
    if c.gnss_gm_sigma_m > 0:
        diag = np.concatenate([diag, gm**2])
    if model.time_offset:
        diag = np.concatenate([diag, [c.time_offset_sigma_s**2]])
    if model.clock_systems > 0:
        # the receiver clock from the single-point solution at the start: its bias as well
        # known as the fix's position, the other systems' offsets likewise, its drift as
        # the Dopplers tell it
        b_var = float(np.sum(pos_var))
        diag = np.concatenate(
            [diag, np.full(model.clock_systems, b_var), [CLOCK_DRIFT_PRIOR_SIGMA_MPS**2]]
        )
    p0 = np.zeros((n, n))
    p0[np.diag_indices(n)] = diag
    if c.gnss_gm_sigma_m > 0:
        # the first fix carries the GNSS error: position error = e + white, ê = 0 (error −e)
        ie = 21 if model.scale_factors else 15
        for a in range(3):
            p0[a, ie + a] = p0[ie + a, a] = -(gm[a] ** 2)
    return p0, gm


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
    moving: np.ndarray | None = None,
) -> tuple:
    """The navigator's start at fix ``j0``: roll, pitch, yaw [rad] (levelled at the standstill
    before it when there was one, else from the specific force against the GNSS acceleration,
    weighed by what the moving fixes ``moving`` say of that acceleration's error:
    :func:`motion_tilt_spreads`; the heading from the course), the gyro bias [rad/s] from the
    standstill, the IMU's position (rad, rad, m) and NED velocity [m/s] from the fix through
    the lever arm, the lever arm in NED [m], how the start was found, and the tilt's sigma
    [deg] where the motion gave it (else None)."""
    tilt_sd = None
    if f_mean is not None:
        roll = math.atan2(-f_mean[1], -f_mean[2])
        pitch = math.atan2(f_mean[0], math.hypot(f_mean[1], f_mean[2]))
        how = "levelled at the standstill before it, heading from the course"
    else:
        vel_for_tilt = np.column_stack([course_vel, np.nan_to_num(fixes.vel_ned[:, 2])])
        tilt_spreads = None
        if moving is not None:
            tilt_spreads = motion_tilt_spreads(t, f_frd, fixes, vel_for_tilt, moving)
        roll, pitch, tilt_sd = _tilt_in_motion(f_frd, t, k0, fixes, j0, vel_for_tilt, tilt_spreads)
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
    tilt_sd = None if tilt_sd is None else math.degrees(tilt_sd)
    return roll, pitch, yaw, bg0, llh0, v0, lever_ned, how, tilt_sd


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
    # the heading roughening honours [filter] as the 1-D filters do: the same kernel code and
    # Liu–West shrinkage (roughening 0: none; roughening_preserve_variance: Liu–West)
    kernel, shrink_a = ParticleFilterSettings.from_config(cfg.filter).roughening_kernel()
    opts[OPT_ROUGH_KERNEL] = kernel
    opts[OPT_ROUGH_SHRINK] = shrink_a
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


def noise_settings(
    cfg: PfnavConfig, t: np.ndarray, w_frd: np.ndarray, f_frd: np.ndarray
) -> tuple[PfnavConfig, dict]:
    """The accelerometer and gyro noise densities the filter assumes: the config's where it
    sets them, else what the log shows (:func:`pfnav.sensors.noise.white_noise_density`: the
    sensor's white noise with the platform's vibration, which a datasheet does not know), but
    never below the sensor's own noise at rest (``[allan]``, from ``pfnav allan``)."""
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
        floor = getattr(cfg.allan, name)
        upd[name] = max(q, floor)
        info[name] = {"value": upd[name], "source": "estimated from the log"}
        if floor > q:
            # a moving log quieter than the sensor at rest: its estimate is off, not the sensor
            info[name] |= {"source": "the sensor's noise at rest ([allan])", "from_log": q}
    if upd:
        cfg = cfg.model_copy(update={"strapdown": c.model_copy(update=upd)})
    return cfg, info


SLOW_SHARE_MIN = 0.2  # the least share of a receiver's reported σ taken as slow wander


def gnss_error_settings(
    cfg: PfnavConfig, fixes: Fixes3D, keep: np.ndarray | None = None
) -> tuple[PfnavConfig, dict]:
    """The slow (Gauss–Markov) GNSS error the filter carries: the fixes' reported horizontal
    sigma (median) less the white jitter the fixes themselves show
    (:func:`pfnav.sensors.noise.fix_white_sigma`, over the fixes ``keep`` leaves the filter),
    never more than the configured sigma. A receiver that says 1 cm has no metre-level wander
    to carry (a 2 m state on RTK fixes lets the track float); one whose 0.4 m is mostly
    fix-to-fix jitter is averaged down by the filter, which a state carrying all of it would
    not do (a 95 % region that covers everything). Where the fixes cannot tell the split
    (too few, uneven), all the reported sigma is taken as slow: the pessimistic side. Where
    the positions against the receiver's own velocities bound the wander below that
    (:func:`pfnav.sensors.noise.fix_slow_sigma`: a σ over-declared, most of it neither
    jitter nor wander), the bound is taken, never below :data:`SLOW_SHARE_MIN` of the
    reported σ."""
    from pfnav.sensors.noise import fix_slow_sigma, fix_white_sigma

    gm = cfg.strapdown.gnss_gm_sigma_m
    sd = fixes.std_ned[:, :2]
    reported = float(np.nanmedian(sd)) if np.isfinite(sd).any() else None
    info: dict = {"configured": gm, "used": gm, "reported_median_m": reported}
    if gm <= 0.0 or reported is None or reported <= 0.0:
        return cfg, info
    keep = np.ones(fixes.t.size, bool) if keep is None else keep
    lat, lon = np.degrees(fixes.llh[:, 0]), np.degrees(fixes.llh[:, 1])
    enu = geodetic_to_enu(lat, lon, fixes.llh[:, 2], (lat[0], lon[0], fixes.llh[0, 2]))
    pos_ne = enu[:, [1, 0]]
    white, how = fix_white_sigma(fixes.t[keep], pos_ne[keep], fixes.vel_ned[keep, :2])
    info["white_from_fixes_m"] = None if not math.isfinite(white) else white
    info["white_method"] = how
    # the white share the fixes vouch for (two standard errors under the point figure)
    w = min(how["sigma_low_m"], reported) if math.isfinite(white) else 0.0
    # a receiver whose jitter reaches its whole reported σ under-reports it; it still wanders
    # (all receivers do), so the slow state keeps a fifth of the σ rather than vanishing
    slow = max(math.sqrt(max(reported**2 - w**2, 0.0)), SLOW_SHARE_MIN * reported)
    why = (
        "the fixes' reported sigma less the white jitter they show"
        if w > 0.0
        else "capped at the fixes' reported sigma"
    )
    # what the positions against the receiver's own velocities allow of a wander: a
    # receiver that over-declares its sigma (3.4x on #23's car) has most of the reported
    # figure in neither the jitter nor the wander, and the state would carry it as wander
    slow_high, slow_how = fix_slow_sigma(
        fixes.t[keep], pos_ne[keep], fixes.vel_ned[keep, :2], cfg.strapdown.gnss_gm_tau_s, w,
        fixes.vel_lag_s,
    )  # fmt: skip
    info["slow_from_fixes_m"] = None if not math.isfinite(slow_high) else slow_high
    info["slow_method"] = slow_how
    # (never below the fifth of the reported σ: what the Doppler shares with the code, the
    # troposphere's, the orbit's, the clock's, does not show in p − ∫v)
    floor = SLOW_SHARE_MIN * reported
    if math.isfinite(slow_high) and max(slow_high, floor) < slow:
        slow = max(slow_high, floor)
        why = "the wander the positions show against the receiver's velocities (its upper bound)"
    if slow < gm:
        info["used"] = slow
        info["why"] = why
        upd = {"gnss_gm_sigma_m": slow}
        cfg = cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=upd)})
    return cfg, info


# A receiver whose positions are off by SIGMA still measures its velocity from the Doppler
# shift, an order of magnitude better per second: 2 m of position error beside 0.1 m/s.
DEGRADE_VEL_PER_POS = 0.05  # m/s of velocity noise per m of position noise


def degrade_fixes(fixes: Fixes3D, spec: GnssDegrade) -> Fixes3D:
    """A seeded, noisier copy of the fixes: ``sigma`` [m] per horizontal axis (1.5× that
    vertically), white (``tau`` ≤ 0) or Gauss–Markov with correlation time ``tau`` [s], and
    white noise of ``DEGRADE_VEL_PER_POS``·``sigma`` [m/s] on each velocity axis; the
    reported sigmas become the degradation's."""
    from pfnav.sensors.gauss_markov import simulate_gauss_markov

    sigma, tau = spec.sigma_m, spec.tau_s
    rng = np.random.default_rng(spec.seed)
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
    vel_sd = np.full((k, 3), vel_sigma)
    # an axis the receiver did not measure stays unmeasured
    vel_sd[fixes.vel_std_ned == NO_AXIS_SIGMA_MPS] = NO_AXIS_SIGMA_MPS
    sd = (np.tile(scale, (k, 1)), vel_sd)
    return Fixes3D(fixes.t, llh, vel, *sd, fixes.vel_lag_s)


def degraded_config(cfg: PfnavConfig, spec: GnssDegrade) -> PfnavConfig:
    """The configuration that tells the filter what ``--gnss-degrade SIGMA[:TAU]`` did: white
    noise (``tau`` ≤ 0) or a Gauss–Markov error of that sigma and time."""
    sigma, tau = spec.sigma_m, spec.tau_s
    upd = {"gnss_gm_sigma_m": 0.0} if tau <= 0 else {"gnss_gm_sigma_m": sigma, "gnss_gm_tau_s": tau}
    return cfg.model_copy(update={"strapdown": cfg.strapdown.model_copy(update=upd)})
