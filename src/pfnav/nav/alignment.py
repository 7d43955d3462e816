"""Alignment of an IMU to its platform from the data, in motion: the mount from GNSS.

The mount is the rotation ``R`` that takes the IMU's (axis-mapped) specific force to the
platform's forward-right-down frame, ``f_frd = R f_imu``. A platform that moves along its
forward axis and is level on average (a car; a walker carrying the sensor the same way)
feels, in its own frame, a specific force the GNSS velocity predicts::

    f_frd = (d|v|/dt + g·sin γ,  |v|·dχ/dt,  −g·cos γ)

(χ the course, γ the climb angle from the vertical velocity: a forward accelerometer reads
the grade's share of gravity). ``R`` is the rotation that best maps the IMU's smoothed specific
force onto that series over the moving epochs — Wahba's problem, solved by SVD
(:meth:`scipy.spatial.transform.Rotation.align_vectors`). Gravity fixes roll and pitch,
speed changes and turns fix the yaw; no standstill is needed and any orientation works (upside
down, turned 90°, or no axis map at all). A constant accelerometer bias tilts the answer by
about b/g (as levelling at a standstill does) but leaves the yaw alone: it adds a vector along
the mean specific force, which is vertical.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.ndimage import uniform_filter1d

G0 = 9.80665


def platform_specific_force(t_gnss: np.ndarray, vel_ned: np.ndarray) -> np.ndarray:
    """The specific force [m/s²] a platform moving along its forward axis feels in its FRD
    frame, from the GNSS velocity (M, 3) NED [m/s] at times ``t_gnss`` [s]."""
    speed = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
    course = np.unwrap(np.arctan2(vel_ned[:, 1], vel_ned[:, 0]))
    sin_g = -vel_ned[:, 2] / np.maximum(np.linalg.norm(vel_ned, axis=1), 0.1)
    cos_g = np.sqrt(np.clip(1.0 - sin_g**2, 0.0, 1.0))
    return np.stack(
        [
            np.gradient(speed, t_gnss) + G0 * sin_g,
            speed * np.gradient(course, t_gnss),
            -G0 * cos_g,
        ],
        axis=1,
    )


def clear_of_unused(use: np.ndarray, n: int) -> np.ndarray:
    """The fixes at least ``n`` fixes away from any that may not be used: what a smoothing
    over ``2n + 1`` fixes computes there holds nothing of an outage window."""
    bad = ~np.asarray(use, bool)
    if not bad.any():
        return ~bad
    near = uniform_filter1d(bad.astype(float), 2 * n + 1, mode="nearest") > 1e-12
    return ~near


def estimate_mount(
    t_imu: np.ndarray,
    f_imu: np.ndarray,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    use: np.ndarray | None = None,
    min_speed_mps: float = 0.5,
    smoothing_s: float = 1.0,
) -> tuple[tuple[float, float, float], dict]:
    """The mount's roll, pitch, yaw [deg] (``f_frd = R(roll, pitch, yaw) f_imu``, z-y-x order)
    from the IMU's specific force against the GNSS velocity (see the module notes).

    Parameters
    ----------
    t_imu : (K,) array
        IMU times [s], on the GNSS clock.
    f_imu : (K, 3) array
        Specific force [m/s²] in the IMU's (axis-mapped) frame.
    t_gnss, vel_ned : (M,), (M, 3) arrays
        Fix times [s] and NED velocities [m/s].
    use : (M,) bool array, optional
        Fixes that may be used (e.g. not inside a test outage).
    min_speed_mps : float
        Epochs slower than this say nothing of the course and are left out [m/s].
    smoothing_s : float
        Both series are averaged over this window [s] (steps, vibration, the GNSS
        derivative's noise).

    Returns
    -------
    (roll, pitch, yaw), info
        ``info``: the method, the epochs used, the residual's RMS [m/s²], the standard
        deviations of the tilt and of the yaw [deg] (from the residual and the excitation; the
        smoothing window counts as one independent sample), and the correlation of the rotated
        horizontal force with the GNSS one.

    Raises
    ------
    ValueError
        When fewer than 20 epochs move, or the motion never accelerates horizontally.
    """
    if np.all(np.ptp(f_imu, axis=0) < 1e-6):
        raise ValueError("the IMU's specific force never varies (a dead or unplugged sensor?)")
    dt_imu = float(np.median(np.diff(t_imu)))
    n_imu = max(1, int(round(0.25 / dt_imu)))
    f_s = np.stack(
        [np.interp(t_gnss, t_imu, uniform_filter1d(f_imu[:, j], n_imu)) for j in range(3)], axis=1
    )
    f_p = platform_specific_force(t_gnss, vel_ned)
    dt_g = float(np.median(np.diff(t_gnss)))
    n_g = max(1, int(round(smoothing_s / dt_g)))
    f_s = uniform_filter1d(f_s, n_g, axis=0)
    f_p = uniform_filter1d(f_p, n_g, axis=0)
    speed = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
    m = (speed > min_speed_mps) & (t_gnss >= t_imu[0]) & (t_gnss <= t_imu[-1])
    m &= np.isfinite(f_p).all(axis=1)
    if use is not None:
        m &= clear_of_unused(use, n_g + 1)
    if m.sum() < 20:
        raise ValueError(
            f"only {int(m.sum())} fixes faster than {min_speed_mps} m/s inside the IMU log: "
            "too few to find the mount"
        )
    from scipy.spatial.transform import Rotation  # (scipy.spatial: 0.3 s to import)

    rot, _ = Rotation.align_vectors(f_p[m], f_s[m])
    res = f_p[m] - rot.apply(f_s[m])
    rms = float(np.sqrt(np.mean(np.sum(res**2, axis=1))))
    n_eff = max(1.0, m.sum() / n_g)
    horiz = f_p[m, :2] - f_p[m, :2].mean(axis=0)
    excitation = float(np.sqrt(np.mean(np.sum(horiz**2, axis=1))))
    if excitation < 1e-3:
        raise ValueError("the motion never accelerates horizontally: the mount's yaw is unseen")
    sd_tilt = math.degrees(rms / (G0 * math.sqrt(n_eff)))
    sd_yaw = math.degrees(rms / (excitation * math.sqrt(n_eff)))
    rotated = rot.apply(f_s[m])[:, :2] - rot.apply(f_s[m])[:, :2].mean(axis=0)
    corr = float(np.corrcoef(rotated.ravel(), horiz.ravel())[0, 1])
    yaw, pitch, roll = rot.as_euler("ZYX", degrees=True)
    info = {
        "method": "specific force against the GNSS acceleration in motion (Wahba)",
        "epochs": int(m.sum()),
        "residual_rms_mps2": rms,
        "sigma_tilt_deg": sd_tilt,
        "sigma_yaw_deg": sd_yaw,
        "correlation": corr,
    }
    return (float(roll), float(pitch), float(yaw)), info


def level_yaw(
    t_imu: np.ndarray,
    f_level: np.ndarray,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    use: np.ndarray,
    smoothing_s: float = 1.0,
) -> float:
    """The yaw [deg] that turns the levelled IMU's horizontal specific force onto the
    platform's (forward, right) one — the planar Procrustes fit, both series mean-removed so
    that the biases and the mean grade drop out::

        ψ = atan2(Σ (f_x a_right − f_y a_fwd), Σ (f_x a_fwd + f_y a_right))
    """
    n_imu = max(1, int(round(0.25 / float(np.median(np.diff(t_imu))))))
    fx, fy = (np.interp(t_gnss, t_imu, uniform_filter1d(f_level[:, j], n_imu)) for j in (0, 1))
    f_p = platform_specific_force(t_gnss, vel_ned)
    n_g = max(1, int(round(smoothing_s / float(np.median(np.diff(t_gnss))))))
    af, ar, fx, fy = (uniform_filter1d(x, n_g) for x in (f_p[:, 0], f_p[:, 1], fx, fy))
    x0, y0 = fx[use] - fx[use].mean(), fy[use] - fy[use].mean()
    af, ar = af[use] - af[use].mean(), ar[use] - ar[use].mean()
    return math.degrees(math.atan2(np.sum(x0 * ar - y0 * af), np.sum(x0 * af + y0 * ar)))


def mount_rotation(
    t_imu: np.ndarray,
    f_imu: np.ndarray,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    roll_deg: float | None,
    pitch_deg: float | None,
    yaw_deg: float | None,
    use: np.ndarray | None = None,
    rest_speed_mps: float = 0.2,
) -> tuple[tuple[float, float, float], dict | None]:
    """The mount's (roll, pitch, yaw) [deg]: the configured angles, the others estimated;
    ``info`` is None when all three were given.

    Where the platform stands (GNSS speed below ``rest_speed_mps`` for at least 50 IMU
    samples, anywhere in the log) the tilt comes from gravity there — no acceleration to
    model — and the yaw from the motion on the levelled axes (:func:`level_yaw`); a log that
    never stands gets the whole rotation from the motion (:func:`estimate_mount`). Both are
    reported: ``info["in_motion_rpy_deg"]`` is the in-motion fit either way."""
    from pfnav.nav.frames import roll_pitch_from_gravity, rotation_rpy

    given = (roll_deg, pitch_deg, yaw_deg)
    if all(a is not None for a in given):
        return (float(roll_deg), float(pitch_deg), float(yaw_deg)), None
    est, info = estimate_mount(t_imu, f_imu, t_gnss, vel_ned, use)
    info["in_motion_rpy_deg"] = list(est)
    speed_imu = np.interp(t_imu, t_gnss, np.linalg.norm(vel_ned, axis=1))
    rest = speed_imu < rest_speed_mps
    if use is not None:
        # a standstill inside an outage window is not known to be one
        clear = clear_of_unused(use, 2)
        rest &= np.interp(t_imu, t_gnss, clear.astype(float)) > 0.999
    if rest.sum() >= 50:
        roll, pitch = roll_pitch_from_gravity(np.median(f_imu[rest], axis=0)[None, :])
        f_level = f_imu @ rotation_rpy(roll, pitch, 0.0).T
        speed = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
        moving = (speed > 0.5) & (t_gnss >= t_imu[0]) & (t_gnss <= t_imu[-1])
        if use is not None:
            n_g = max(1, int(round(1.0 / float(np.median(np.diff(t_gnss))))))
            moving &= clear_of_unused(use, n_g + 1)
        est = (roll, pitch, level_yaw(t_imu, f_level, t_gnss, vel_ned, moving))
        info["method"] = "tilt levelled where the platform stands, yaw from the motion"
        info["rest_samples"] = int(rest.sum())
    rpy = tuple(float(g) if g is not None else e for g, e in zip(given, est, strict=True))
    info["estimated_rpy_deg"] = list(est)
    return rpy, info


def forward_axis_yaw(
    t_imu: np.ndarray,
    f_level: np.ndarray,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    min_speed_mps: float = 0.5,
    use: np.ndarray | None = None,
) -> float:
    """The yaw [deg] of the levelled IMU axis whose specific force best predicts the
    along-track acceleration d|v|/dt (least squares over the moving epochs, both series
    mean-removed): the along-track model's own forward axis, which reads nothing of the turns
    (and leaves the grade's share of gravity to the model's bias, as the model does).

    :func:`estimate_mount` fits the whole rotation to the forward and the centripetal
    acceleration alike; a model that only sees the forward axis is served best by the axis that
    explains the forward acceleration (on drive0708 the two differ by 3°, and the 1-D filters
    are 10-20 % more accurate on this one). ``use`` marks the fixes it may see: IMU samples
    between fixes not to be used (an outage window) are left out too."""
    a_fwd = np.gradient(np.linalg.norm(vel_ned, axis=1), t_gnss)
    n_g = max(1, int(round(1.0 / float(np.median(np.diff(t_gnss))))))
    a = np.interp(t_imu, t_gnss, uniform_filter1d(a_fwd, n_g))
    speed = np.interp(t_imu, t_gnss, np.hypot(vel_ned[:, 0], vel_ned[:, 1]))
    m = speed > min_speed_mps
    if use is not None:
        clear = clear_of_unused(use, n_g + 1)
        m &= np.interp(t_imu, t_gnss, clear.astype(float)) > 0.999
    fx = f_level[m, 0] - f_level[m, 0].mean()
    fy = f_level[m, 1] - f_level[m, 1].mean()
    c, *_ = np.linalg.lstsq(np.stack([fx, fy], axis=1), a[m] - a[m].mean(), rcond=None)
    return float(np.degrees(np.arctan2(-c[1], c[0])))


WALKING_SPEED_MAX_MPS = 2.5  # a brisk walk; cars, bicycles and runners go faster


def detect_platform(speed_mps: np.ndarray, min_speed_mps: float = 0.5) -> tuple[str, str]:
    """``("pedestrian" | "vehicle", why)`` from the fixes' horizontal speeds [m/s]: a platform
    whose moving speed (95th percentile) stays at walking pace is taken for a walker.

    The speed tells a car from a walker on every log pfnav has seen; a handheld sensor damps
    the steps too much for their 1–3 Hz band to tell it more reliably (on drive0708 that band
    holds 0.32 m/s² of vibration, on walk0827 0.45 m/s² of steps). A slow wheeled robot is
    taken for a walker: it then gets the walker's looser velocity constraint, which still
    holds for it. Set ``[strapdown] platform`` to overrule."""
    moving = speed_mps[np.isfinite(speed_mps) & (speed_mps > min_speed_mps)]
    if moving.size < 10:
        return "vehicle", "too few moving fixes to tell: vehicle assumed"
    p95 = float(np.percentile(moving, 95))
    if p95 < WALKING_SPEED_MAX_MPS:
        return "pedestrian", f"moving speed at walking pace (95th percentile {p95:.2f} m/s)"
    return "vehicle", f"moving speed beyond walking pace (95th percentile {p95:.2f} m/s)"


def _offset_iteration(slope_at, search_s: float) -> tuple[float | None, dict | None]:
    """The clock offset τ [s] at which ``slope_at(τ)`` — a :func:`robust_slope` fit of the
    residual on the rate it is first order in, None when it cannot be fitted — has no slope
    left: Gauss–Newton steps of at most 0.1 s (the line is only first order in τ − τ*) inside
    ±``search_s``. Returns (τ, the last fit); τ None when it ends at the edge or does not
    settle, the fit None when one could not be made."""
    tau, step = 0.0, 1.0
    for _ in range(40):
        fit = slope_at(tau)
        if fit is None:
            return None, None
        step = float(np.clip(fit["slope"], -0.1, 0.1))
        tau = float(np.clip(tau - step, -search_s, search_s))
        if abs(step) < 1e-6:
            break
    if abs(abs(tau) - search_s) < 1e-9 or abs(step) >= 1e-6:
        return None, fit
    return tau, fit


def estimate_time_offset(
    t_imu: np.ndarray,
    f_imu: np.ndarray,
    w_imu: np.ndarray | None,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    search_s: float = 0.5,
    min_speed_mps: float = 0.5,
    lever_arm_frd_m: np.ndarray | None = None,
    time_sigma_s: float = 0.0,
) -> tuple[float, dict]:
    """The offset τ [s] to add to the IMU's time stamps so that its heading turns as the GNSS
    course does, and how well they agree.

    The course χ of each moving fix against the gyro's integrated yaw ψ (the rate about the
    mean specific force, up whatever the mount: no mount needed yet; integrated as the
    mechanization does, each sample the mean rate over the interval ending at its stamp),
    read at the fix's time less τ: χ_j − ψ(t_j − τ) is a constant (the mount's yaw), a
    trend (the gyro's bias) and the course's noise only at the true τ. Both series are
    band-passed alike on the fixes' own time stamps (:func:`band_pass`: offsets and trends
    cancel on any spacing, nothing bridges a gap) and τ is found by Gauss–Newton over the
    residuals with a Huber loss, each fix weighted by its speed² (the course's noise is the
    velocity's over the speed). No grid and no difference of consecutive fixes: a missing,
    late or extra fix moves τ by its share of the information only. Turns carry it; a log
    without them (or without a gyro) gets τ = 0 and says why. An offset of 0.1 s at 20°/s
    turns is 2° of heading, and on drive0708 the 3-D windows end 1.5–3× further off
    without it. The antenna's course leads the body's in a turn by its lever arm
    (``lever_arm_frd_m``, [m], the filter's): a forward arm l turns the velocity by
    atan(l·r / v), which read as time is l/v (30 ms for 0.3 m at 10 m/s); the course is
    taken back to the body's first. The σ of τ is folded in as a shrinkage towards 0 with a
    prior σ of ``OFFSET_PRIOR_S`` (τ·σ0²/(σ0² + σ²)): a log that tells τ poorly gets less of
    it, smoothly, with no threshold that one fix more or less could cross."""
    if w_imu is None:
        return 0.0, {"estimated": False, "why": "no gyro"}
    up = f_imu.mean(axis=0)
    up /= np.linalg.norm(up)
    yaw_rate = -(w_imu @ up)  # about the down axis, as the course turns
    psi = np.concatenate([[0.0], np.cumsum(yaw_rate[1:] * np.diff(t_imu))])
    speed = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
    m = np.isfinite(speed) & (speed > min_speed_mps)
    m &= (t_gnss > t_imu[0] + search_s) & (t_gnss < t_imu[-1] - search_s)
    if m.sum() < 20:
        return 0.0, {"estimated": False, "why": "too few moving fixes to line the gyro up with"}
    t, v = t_gnss[m], vel_ned[m]
    course = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    seg = time_segments(t, 2.5 * float(np.median(np.diff(t))))
    w = speed[m] ** 2
    half_rate = 0.05  # the Jacobian's rate: ψ's slope over 0.1 s, the vibration averaged

    lever = np.zeros(3) if lever_arm_frd_m is None else np.asarray(lever_arm_frd_m, float)

    def at(tau: float) -> tuple[np.ndarray, np.ndarray]:
        x = t - tau
        rate = (np.interp(x + half_rate, t_imu, psi) - np.interp(x - half_rate, t_imu, psi)) / (
            2 * half_rate
        )
        # the antenna moves sideways at r·l_x in the body's frame, at its speed |v|: its
        # course is the heading plus asin(r·l_x / |v|)
        slip = np.arcsin(np.clip(rate * lever[0] / speed[m], -1.0, 1.0))
        return np.interp(x, t_imu, psi) + slip, rate

    _, rate0 = at(0.0)
    if np.std(rate0) < math.radians(1.0):
        return 0.0, {"estimated": False, "why": "too few turns to line the gyro up with"}

    def slope_at(tau: float) -> dict | None:
        # χ − ψ(t − τ) ≈ c + (τ − τ*)·r: the slope on the rate is how far τ is off
        psi_at, rate = at(tau)
        return robust_slope(t, seg, rate, course - psi_at, w, OFFSET_BAND_S)

    tau, fit = _offset_iteration(slope_at, search_s)
    if fit is None:
        return 0.0, {"estimated": False, "why": "too few moving fixes to line the gyro up with"}
    if tau is None:
        why = f"the gyro lines up with the course beyond ±{search_s} s (or not at all)"
        return 0.0, {"estimated": False, "why": why}
    psi_at, _ = at(tau)
    corr = band_correlation(t, seg, course, psi_at, w, OFFSET_BAND_S)
    method = "course against the integrated gyro, band-passed on the fixes' times (Huber)"
    poor = f"gyro and course agree poorly (correlation {corr:.2f})"
    return _offset_result(tau, fit, corr, time_sigma_s, method, poor)


def estimate_time_offset_speed(
    t_imu: np.ndarray,
    f_imu: np.ndarray,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    search_s: float = 0.5,
    min_speed_mps: float = 0.5,
    time_sigma_s: float = 0.0,
) -> tuple[float, dict]:
    """The offset τ [s] to add to the IMU's time stamps so that its forward specific force
    changes the speed when the fixes' speed changes — the clock where there are too few
    turns for :func:`estimate_time_offset` (a highway). The same fit on the fixes' own time
    stamps: the fixes' speed |v| against the IMU's specific force integrated (no difference
    of fixes, no derivative of the speeds), read at t − τ, is a constant, a trend (the bias,
    a steady grade) and noise only at the true τ; the forward axis is no mount's but the
    combination c of the three integrated axes that best explains the band-passed speed (a
    least-squares fit at each τ), and τ comes from Gauss–Newton on c·f (Huber, band-passed
    alike: :func:`robust_slope`). Shrunk towards 0 by its σ as the gyro's is, and refused
    below a correlation of 0.5 (τ = 0, and why)."""
    speed = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
    m = np.isfinite(speed) & (speed > min_speed_mps)
    m &= (t_gnss > t_imu[0] + search_s) & (t_gnss < t_imu[-1] - search_s)
    if m.sum() < 20:
        return 0.0, {"estimated": False, "why": "too few moving fixes to read speed changes"}
    t, v = t_gnss[m], speed[m]
    seg = time_segments(t, 2.5 * float(np.median(np.diff(t))))
    w = np.ones(t.size)
    dt = np.diff(t_imu)
    big = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(0.5 * (f_imu[1:] + f_imu[:-1]) * dt[:, None], 0)]
    )
    n_s = max(1, int(round(0.1 / float(np.median(dt)))))
    f_s = uniform_filter1d(f_imu, n_s, axis=0)  # the Jacobian's force: the vibration averaged

    def at(tau: float) -> tuple[np.ndarray, np.ndarray]:
        x = t - tau
        return (
            np.stack([np.interp(x, t_imu, big[:, j]) for j in range(3)], axis=1),
            np.stack([np.interp(x, t_imu, f_s[:, j]) for j in range(3)], axis=1),
        )

    def axis(big_at: np.ndarray) -> np.ndarray | None:
        bf, full, _ = band_pass(t, seg, big_at, w, SPEED_BAND_S)
        bv, _, _ = band_pass(t, seg, v[:, None], w, SPEED_BAND_S)
        if full.sum() < 20:
            return None
        c, *_ = np.linalg.lstsq(bf[full], bv[full, 0], rcond=None)
        return c

    fx = f_imu - f_imu.mean(axis=0)
    if float(np.sqrt(np.mean(np.sum(fx**2, axis=1)))) < 0.05:
        return 0.0, {"estimated": False, "why": "the speed hardly changes"}

    def slope_at(tau: float) -> dict | None:
        big_at, f_at = at(tau)
        c = axis(big_at)
        if c is None:
            return None
        return robust_slope(t, seg, f_at @ c, v - big_at @ c, w, SPEED_BAND_S)

    tau, fit = _offset_iteration(slope_at, search_s)
    if fit is None:
        return 0.0, {"estimated": False, "why": "too few moving fixes to read speed changes"}
    if tau is None:
        why = f"the speed changes line up beyond ±{search_s} s (or not at all)"
        return 0.0, {"estimated": False, "why": why}
    big_at, _ = at(tau)
    c = axis(big_at)  # the last step moved τ by under 1 µs: the axis is the fit's
    corr = band_correlation(t, seg, v, big_at @ c, w, SPEED_BAND_S)
    method = "speed against the integrated specific force, band-passed on the fixes' times (Huber)"
    poor = f"speed changes and specific force agree poorly (correlation {corr:.2f})"
    return _offset_result(tau, fit, corr, time_sigma_s, method, poor)


def _offset_result(
    tau: float, fit: dict, corr: float, time_sigma_s: float, method: str, poor: str
) -> tuple[float, dict]:
    """A clock fit's offset [s] and its report: refused when the band-passed series correlate
    under 0.5 (``poor`` says why); else τ's σ holds the fix times' own (``time_sigma_s``: the
    fixes' times are the positions' less the velocity lag L, and an error in L moves τ one for
    one) beside the fit's, and τ is shrunk towards 0 by the prior :data:`OFFSET_PRIOR_S`."""
    if corr < 0.5:
        return 0.0, {"estimated": False, "why": poor, "found_s": tau, "correlation": corr}
    if not math.isfinite(fit["sigma"]):
        why = (f"its fixes span {fit['blocks']} stretch(es) of the fit's window: too few to "
               "say how sure the offset is")  # fmt: skip
        return 0.0, {"estimated": False, "why": why, "found_s": tau, "correlation": corr}
    sigma = math.hypot(fit["sigma"], time_sigma_s)
    shrink = OFFSET_PRIOR_S**2 / (OFFSET_PRIOR_S**2 + sigma**2)
    info = {
        "estimated": True,
        "offset_s": tau * shrink,
        "sigma_s": sigma,
        "correlation": corr,
        "epochs": fit["samples"],
        "method": method,
        "found_s": tau,
        "shrink": shrink,
        "fit_sigma_s": fit["sigma"],
        "lag_sigma_s": time_sigma_s,
    }
    return tau * shrink, info


def best_time_offset(turns: tuple[float, dict], speeds: tuple[float, dict]) -> tuple[float, dict]:
    """Of the clock read from the turns (:func:`estimate_time_offset`) and from the speed
    changes (:func:`estimate_time_offset_speed`): the turns' wherever they were read (each
    fit already refused below a correlation of 0.5), the speed changes' where only they were;
    neither read, τ = 0 with the prior's σ (``OFFSET_PRIOR_S``), so that what follows knows
    the clock is unknown. Both fits are reported (``from_turns``, ``from_speed_changes``).

    Not the smaller σ: the speed fit carries biases its σ does not show (a grade's share of
    gravity turns with the pitch, a body's pitch with its acceleration) — on drive0708 it
    reads −0.31 s (σ 28 ms) against the turns' −0.24 s (σ 1.4 ms), and on a simulated drive
    with half its fixes at 1 Hz 0.116 s (σ 2.8 ms) against a true 0.08 s, where the turns
    read 0.083 s."""
    (tau_t, info_t), (tau_s, info_s) = turns, speeds
    both = {"from_turns": info_t, "from_speed_changes": info_s}
    if info_t.get("estimated"):
        return tau_t, {**info_t, "read_from": "turns", **both}
    if info_s.get("estimated"):
        return tau_s, {**info_s, "read_from": "speed changes", **both}
    why = f"neither turns ({info_t.get('why')}) nor speed changes ({info_s.get('why')})"
    return 0.0, {"estimated": False, "why": why, "offset_s": 0.0,
                 "sigma_s": OFFSET_PRIOR_S, **both}  # fmt: skip


def resolve_platform(setting: str, vel_ned: np.ndarray) -> tuple[str, str]:
    """``(platform, how)``: the configured platform, or for ``"auto"`` the one
    :func:`detect_platform` tells from the fixes' NED velocities [m/s]."""
    if setting == "auto":
        return detect_platform(np.hypot(vel_ned[:, 0], vel_ned[:, 1]))
    return setting, "configured"


def align_imu_clock(
    imu,
    fixes_t: np.ndarray,
    vel_ned: np.ndarray,
    estimate: bool,
    platform: str,
    lever_arm_frd_m: np.ndarray | None = None,
    time_sigma_s: float = 0.0,
) -> dict:
    """Shift ``imu.t`` in place by the offset :func:`estimate_time_offset` finds, when
    ``estimate`` and the platform is a vehicle; returns what was found.

    Only a rigid vehicle turns its body exactly as its path turns. A walker turns the hand (and
    the torso) before the path: on walk0827 the sensor's heading leads the course by 0.6 s
    (correlation 0.97; its yaw rate the course rate by 0.32 s), behaviour and not clock, and
    shifting the IMU by it tripled the outage drift. The lag is reported and not applied.
    ``lever_arm_frd_m``: the antenna's arm [m]; ``time_sigma_s``: the σ [s] of the velocity
    lag taken off ``fixes_t`` (both :func:`estimate_time_offset`)."""
    if not estimate:
        return {"estimated": False, "why": "[imu] estimate_time_offset = false"}
    # a walker's lead is reported, never applied: read it over a wider search (walk0827's
    # heading leads its course by 0.6 s at the band's scales of seconds)
    search = 0.5 if platform == "vehicle" else 1.0
    tau, info = best_time_offset(
        estimate_time_offset(
            imu.t, imu.f_m_s2, imu.w_rad_s, fixes_t, vel_ned, search_s=search,
            lever_arm_frd_m=lever_arm_frd_m, time_sigma_s=time_sigma_s,
        ),
        estimate_time_offset_speed(
            imu.t, imu.f_m_s2, fixes_t, vel_ned, search_s=search, time_sigma_s=time_sigma_s
        ),
    )  # fmt: skip
    if platform != "vehicle" and info.get("estimated"):
        info = {
            "estimated": False,
            "why": f"a {platform} turns before its path: the {tau:+.3f} s lead is not a clock",
            "lead_s": tau,
        }
        return info
    imu.t = imu.t + tau
    return info | {"applied_s": float(tau)}


def velocity_lag(
    t: np.ndarray,
    enu_m: np.ndarray,
    vel_enu: np.ndarray,
    use: np.ndarray | None = None,
    search_s: float = 0.5,
    min_speed_mps: float = 1.0,
    std_m: np.ndarray | None = None,
) -> tuple[float, dict]:
    """How late [s] a receiver's reported velocities are against its own positions.

    Velocities reported L late describe the track at t − L, so the positions less the
    integral P of the reported velocities (trapezoids on the fixes' own time stamps, inside
    each stretch without a gap) are, to first order in L, a constant and L times the reported
    velocity: p(t) − P(t) = c + L·v(t) + noise. Both sides are band-passed alike
    (:func:`band_pass`: offsets, the slow GNSS error and the integrated velocity noise's
    trend cancel, on any spacing of the fixes) and L is their regression slope, with a Huber
    loss, both horizontal axes together, each fix weighted by its reported position σ
    (``std_m``, (M, ≥2) [m]) where there is one. No position is differentiated and nothing
    is interpolated onto a grid: a missing or extra fix moves L by its share of the
    information only (read as a least-squares fit of the positions' slope against
    interpolated velocities, a lag of half a fix interval smoothed the noise best, and one
    deleted fix moved it). Receivers report a velocity averaged over the epoch before
    (drive0708's RTKLIB solution and walk0827's u-blox NAV-PVT alike: 0.13 s at 4 Hz); read
    as current, it bends every turn and misaligns the gyro with the course. The fit's σ
    is reported beside it (``sigma_s``) and carried into the clock's (:func:`align_imu_clock`'s
    ``time_sigma_s``), and L is used as found: RTK fixes tell it to a millisecond, fixes with
    0.5 m of white noise to ±0.04 s. It is not shrunk towards 0: receivers lag by about an
    epoch (0.1–0.25 s), so a prior at 0 pulled a real lag down (to 0.84 of it on a
    simulated drive with 0.5 m fixes) and the clock took the difference. ``use``: the
    fixes that may be used (outside the outage windows; nothing is bridged across one)."""
    use = np.ones(t.size, bool) if use is None else np.asarray(use, bool)
    ok = use & np.all(np.isfinite(vel_enu[:, :2]), axis=1)
    ok &= np.all(np.isfinite(enu_m[:, :2]), axis=1)
    idx = np.flatnonzero(ok)
    if idx.size < 50:
        return 0.0, {"estimated": False, "why": "too few fixes with velocities"}
    tt, e, v = t[idx], enu_m[idx, :2], vel_enu[idx, :2]
    dt = np.diff(tt)
    unused_before = np.cumsum(~use)
    # a new stretch after a gap, or wherever a fix that may not be used lies between
    brk = (dt > 2.5 * float(np.median(dt))) | (np.diff(unused_before[idx]) > 0)
    seg = np.concatenate([[0], np.cumsum(brk)])
    step = 0.5 * (v[1:] + v[:-1]) * dt[:, None]
    step[brk] = 0.0  # each stretch's integral starts afresh (its constant cancels)
    y = e - np.concatenate([np.zeros((1, 2)), np.cumsum(step, axis=0)])
    w = np.ones(tt.size)
    if std_m is not None:
        sd = np.hypot(std_m[idx, 0], std_m[idx, 1]) / math.sqrt(2.0)
        w = np.where(np.isfinite(sd) & (sd > 0), 1.0 / np.maximum(sd, 0.005) ** 2, np.nan)
        w = np.where(np.isfinite(w), w, np.nanmedian(w) if np.isfinite(w).any() else 1.0)
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = speed > min_speed_mps
    if moving.sum() < 50:
        return 0.0, {"estimated": False, "why": "too few moving fixes with velocities"}
    fit = robust_slope(tt, seg, v, y, w, LAG_BAND_S, moving)
    if fit is None:
        return 0.0, {"estimated": False, "why": "too few moving fixes with velocities"}
    lag = float(fit["slope"])
    info = {
        "estimated": True,
        "lag_s": lag,
        # fewer than three of the fit's blocks cannot say how sure it is (None); the lag is
        # applied as found all the same, as it always was (the clock then has its own σ)
        "sigma_s": fit["sigma"] if math.isfinite(fit["sigma"]) else None,
        "rms_mps": fit["rms"],
        "fixes": fit["samples"],
        "method": "positions less the integrated velocities, band-passed (Huber)",
    }
    if abs(lag) > search_s:
        return 0.0, {"estimated": False, "why": "the best lag is beyond the search", "found_s": lag}
    info.update(found_s=lag)
    return lag, info


OFFSET_BAND_S = (0.25, 3.0)  # the clock: half-widths [s] of the band-pass's two lines
# the clock from speed changes: a car's take longer than its turns, and a grade's share of
# gravity on the forward axis is slower still
SPEED_BAND_S = (0.5, 5.0)
LAG_BAND_S = (1.0, 4.0)  # the velocity lag: shorter, the slow GNSS error leaks in beyond
# the prior the clock's estimate shrinks towards 0 with [s]: IMU clocks are off by up to a
# few tenths of a second
FULL_FRACTION = 1.0
OFFSET_PRIOR_S = 0.2


def time_segments(t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """A stretch number per sample: a new stretch wherever the time stamps [s] step by more
    than ``max_gap_s`` — nothing measured bridges such a gap."""
    return np.concatenate([[0], np.cumsum(np.diff(t) > max_gap_s)])


@njit(cache=True)
def _local_lines(
    t: np.ndarray, y: np.ndarray, w: np.ndarray, seg: np.ndarray, half: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's weighted least-squares line through the samples of its stretch within
    ±``half`` [s], evaluated at the sample (sums centred on it: no cancellation on long
    logs), for every column of ``y``; and each window's total weight."""
    k, c = y.shape
    out = np.empty((k, c))
    s0_out = np.empty(k)
    lo = 0
    hi = 0
    for j in range(k):
        while t[lo] < t[j] - half or seg[lo] != seg[j]:
            lo += 1
        if hi < j + 1:
            hi = j + 1
        while hi < k and seg[hi] == seg[j] and t[hi] <= t[j] + half:
            hi += 1
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        for i in range(lo, hi):
            u = t[i] - t[j]
            s0 += w[i]
            s1 += w[i] * u
            s2 += w[i] * u * u
        det = s0 * s2 - s1 * s1
        s0_out[j] = s0
        for m in range(c):
            sy = 0.0
            suy = 0.0
            for i in range(lo, hi):
                u = t[i] - t[j]
                sy += w[i] * y[i, m]
                suy += w[i] * u * y[i, m]
            if det > 1e-12 * s0 * s0 * max(s2 / s0, 1e-12):
                out[j, m] = (s2 * sy - s1 * suy) / det
            else:
                out[j, m] = sy / s0
    return out, s0_out


def band_pass(
    t: np.ndarray, seg: np.ndarray, y: np.ndarray, w: np.ndarray, band_s: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The short local line less the long one (half-widths ``band_s`` [s]) of each column of
    ``y`` (K, C) on the time stamps ``t`` [s], weights ``w``, inside each stretch ``seg``.
    A local line reproduces a line exactly whatever the spacing, so offsets and trends
    cancel on any time stamps; the same filter on both sides of a linear relation keeps it.
    Returns the band-passed series, where at least half the long window lies inside its
    stretch (a mask), and the short window's total weight (the output's information)."""
    y2 = np.ascontiguousarray(y.reshape(t.size, -1), dtype=float)
    w = np.ascontiguousarray(w, dtype=float)
    seg = np.ascontiguousarray(seg, dtype=np.int64)
    t = np.ascontiguousarray(t, dtype=float)
    short, info = _local_lines(t, y2, w, seg, band_s[0])
    long_, _ = _local_lines(t, y2, w, seg, band_s[1])
    first = np.searchsorted(seg, seg, side="left")
    last = np.searchsorted(seg, seg, side="right") - 1
    # at a stretch's ends the long line leans on one side: still exact for offsets and
    # trends, noisier; kept while half its window lies inside (a gap costs little data)
    inside = np.minimum(t + band_s[1], t[last]) - np.maximum(t - band_s[1], t[first])
    full = inside >= band_s[1] * FULL_FRACTION
    return (short - long_).reshape(y.shape), full, info


def robust_slope(
    t: np.ndarray,
    seg: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    w: np.ndarray,
    band_s: tuple[float, float],
    select: np.ndarray | None = None,
) -> dict | None:
    """The slope b of ``y ≈ c + b·x`` (columns pooled) after both are band-passed alike
    (:func:`band_pass`), by iteratively reweighted least squares with Huber's loss (the
    scale from the median absolute residual), and its σ from the residuals summed over
    blocks one long window wide (the band-passed residuals of neighbours are correlated).
    ``select``: the samples that may enter the fit. None when fewer than 20 samples remain."""
    bx, full, info = band_pass(t, seg, x, w, band_s)
    by, _, _ = band_pass(t, seg, y, w, band_s)
    keep = full if select is None else full & select
    if keep.sum() < 20:
        return None
    bx = bx.reshape(t.size, -1)[keep]
    by = by.reshape(t.size, -1)[keep]
    wk = np.repeat(info[keep], bx.shape[1]).reshape(bx.shape)
    block = np.floor((t[keep] - t[0]) / (2 * band_s[1])).astype(np.int64)
    h = np.ones_like(bx)
    b = 0.0
    for _ in range(20):
        ww = wk * h
        den = float(np.sum(ww * bx * bx))
        if not den > 0:
            return None
        b_new = float(np.sum(ww * bx * by)) / den
        z = (by - b_new * bx) * np.sqrt(wk)
        scale = 1.4826 * float(np.median(np.abs(z))) + 1e-300
        h = np.minimum(1.0, 1.345 * scale / np.maximum(np.abs(z), 1e-300))
        done = abs(b_new - b) <= 1e-9 * max(1.0, abs(b_new))
        b = b_new
        if done:
            break
    ww = wk * h
    r = by - b * bx
    g = np.bincount(block, weights=np.sum(ww * bx * r, axis=1))
    g = g[np.bincount(block) > 0]
    # the blocks' scores sum to zero at the fit (its normal equation): B blocks hold B − 1
    # independent ones, so their squares are scaled by B / (B − 1); with fewer than three
    # blocks nothing says how sure the slope is (one block's score is zero: a σ of 0)
    n_blocks = int(g.size)
    if n_blocks < 3:
        sigma = math.inf
    else:
        scale = n_blocks / (n_blocks - 1)
        sigma = math.sqrt(scale * float(np.sum(g * g))) / float(np.sum(ww * bx * bx))
    rms = math.sqrt(float(np.mean(r * r)))
    return {"slope": b, "sigma": sigma, "rms": rms, "samples": int(keep.sum()),
            "blocks": n_blocks}  # fmt: skip


def band_correlation(
    t: np.ndarray,
    seg: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    w: np.ndarray,
    band_s: tuple[float, float],
) -> float:
    """The weighted correlation of two series band-passed alike (:func:`band_pass`)."""
    ba, full, info = band_pass(t, seg, a, w, band_s)
    bb, _, _ = band_pass(t, seg, b, w, band_s)
    ww = info[full]
    ba, bb = ba[full], bb[full]
    num = float(np.sum(ww * ba * bb))
    return num / math.sqrt(float(np.sum(ww * ba * ba) * np.sum(ww * bb * bb)) + 1e-300)
