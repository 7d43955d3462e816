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
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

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


def estimate_time_offset(
    t_imu: np.ndarray,
    f_imu: np.ndarray,
    w_imu: np.ndarray | None,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    search_s: float = 0.5,
    min_speed_mps: float = 0.5,
) -> tuple[float, dict]:
    """The offset τ [s] to add to the IMU's time stamps so that its yaw rate lines up with the
    GNSS course rate (their cross-correlation's peak over ±``search_s``, refined by a parabola
    through the three best lags), and how well they agree.

    The yaw rate is the gyro's component along the mean specific force (up, whatever the
    mount: no mount needed yet); the course rate is the fixes' velocity's, at the moving
    epochs. Turns carry it; a log without them (or without a gyro) gets τ = 0 and says why.
    An offset of 0.1 s at 20°/s turns is 2° of heading, and on drive0708 the 3-D windows
    end 1.5–3× further off without it."""
    if w_imu is None:
        return 0.0, {"estimated": False, "why": "no gyro"}
    up = f_imu.mean(axis=0)
    up /= np.linalg.norm(up)
    yaw_rate = -(w_imu @ up)  # about the down axis, as the course turns
    speed = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
    course = np.unwrap(np.arctan2(vel_ned[:, 1], vel_ned[:, 0]))
    rate = np.gradient(course, t_gnss)
    dt_g = float(np.median(np.diff(t_gnss)))
    m = (speed > min_speed_mps) & (t_gnss > t_imu[0] + search_s) & (t_gnss < t_imu[-1] - search_s)
    if m.sum() < 20 or np.std(rate[m]) < math.radians(1.0):
        return 0.0, {"estimated": False, "why": "too few turns to line the gyro up with"}
    n_imu = max(1, int(round(dt_g / float(np.median(np.diff(t_imu))))))
    yr = uniform_filter1d(yaw_rate, n_imu)  # the same bandwidth as a difference of fixes
    lags = np.arange(-search_s, search_s + 1e-9, 0.005)
    ref = rate[m] - rate[m].mean()
    corr = np.empty(lags.size)
    for i, lag in enumerate(lags):  # a hundred-odd lags, not samples
        x = np.interp(t_gnss[m] - lag, t_imu, yr)
        x = x - x.mean()
        corr[i] = float(np.sum(x * ref) / math.sqrt(np.sum(x * x) * np.sum(ref * ref) + 1e-30))
    k = int(np.argmax(corr))
    if corr[k] < 0.5 or k in (0, lags.size - 1):
        why = f"gyro and course rate agree poorly (correlation {corr[k]:.2f}) or beyond the search"
        return 0.0, {"estimated": False, "why": why}
    c0, c1, c2 = corr[k - 1], corr[k], corr[k + 1]
    den = c0 - 2 * c1 + c2
    frac = 0.5 * (c0 - c2) / den if den < 0 else 0.0
    tau = float(lags[k] + frac * (lags[1] - lags[0]))
    return tau, {
        "estimated": True,
        "offset_s": tau,
        "correlation": float(c1),
        "epochs": int(m.sum()),
    }


def resolve_platform(setting: str, vel_ned: np.ndarray) -> tuple[str, str]:
    """``(platform, how)``: the configured platform, or for ``"auto"`` the one
    :func:`detect_platform` tells from the fixes' NED velocities [m/s]."""
    if setting == "auto":
        return detect_platform(np.hypot(vel_ned[:, 0], vel_ned[:, 1]))
    return setting, "configured"


def align_imu_clock(
    imu, fixes_t: np.ndarray, vel_ned: np.ndarray, estimate: bool, platform: str
) -> dict:
    """Shift ``imu.t`` in place by the offset :func:`estimate_time_offset` finds, when
    ``estimate`` and the platform is a vehicle; returns what was found.

    Only a rigid vehicle turns its body exactly as its path turns. A walker turns the hand (and
    the torso) before the path: on walk0827 the sensor's yaw rate leads the course rate by
    0.32 s (correlation 0.90), behaviour and not clock, and shifting the IMU by it tripled the
    outage drift. The lag is reported and not applied."""
    if not estimate:
        return {"estimated": False, "why": "[imu] estimate_time_offset = false"}
    tau, info = estimate_time_offset(imu.t, imu.f_m_s2, imu.w_rad_s, fixes_t, vel_ned)
    if platform != "vehicle" and info.get("estimated"):
        info = {
            "estimated": False,
            "why": f"a {platform} turns before its path: the {tau:+.3f} s lead is not a clock",
            "lead_s": tau,
        }
        return info
    imu.t = imu.t + tau
    return info


def velocity_lag(
    t: np.ndarray,
    enu_m: np.ndarray,
    vel_enu: np.ndarray,
    use: np.ndarray | None = None,
    search_s: float = 0.5,
    min_speed_mps: float = 1.0,
) -> tuple[float, dict]:
    """How late [s] a receiver's reported velocities are against its own positions: the lag
    L at which the reported horizontal velocity at t best matches the positions' slope at
    t − L (least squares over ±``search_s``, refined by a parabola through the three best
    lags). Receivers report a velocity averaged over the epoch before (drive0708's RTKLIB
    solution and walk0827's u-blox NAV-PVT alike: 0.13 s at 4 Hz); read as current, it
    bends every turn and misaligns the gyro with the course. A log that does not move, or
    whose velocities do not fit the positions better for it, gets 0 and says why. ``use``:
    the fixes that may be used (outside the outage windows)."""
    use = np.ones(t.size, bool) if use is None else use
    ok = use & np.all(np.isfinite(vel_enu[:, :2]), axis=1)
    # only the fixes that may be used, and the slope only where their neighbours are close:
    # nothing across a window's edge
    t, enu_m, vel_enu = t[ok], enu_m[ok], vel_enu[ok]
    if t.size < 3:
        return 0.0, {"estimated": False, "why": "too few fixes with velocities"}
    gap = np.diff(t) > 2.5 * float(np.median(np.diff(t)))
    near = ~(np.concatenate([[True], gap]) | np.concatenate([gap, [True]]))
    speed = np.hypot(vel_enu[:, 0], vel_enu[:, 1])
    m = near & (speed > min_speed_mps) & (t > t[0] + search_s) & (t < t[-1] - search_s)
    if m.sum() < 50:
        return 0.0, {"estimated": False, "why": "too few moving fixes with velocities"}
    slope = np.stack([np.gradient(enu_m[:, j], t) for j in (0, 1)], axis=1)
    lags = np.arange(-search_s, search_s + 1e-9, 0.005)
    rms = np.empty(lags.size)
    for i, lag in enumerate(lags):  # a couple of hundred lags, not samples
        se = np.interp(t[m] - lag, t, slope[:, 0])
        sn = np.interp(t[m] - lag, t, slope[:, 1])
        rms[i] = math.sqrt(float(np.mean((se - vel_enu[m, 0]) ** 2 + (sn - vel_enu[m, 1]) ** 2)))
    k = int(np.argmin(rms))
    at0 = float(rms[np.argmin(np.abs(lags))])
    if k in (0, lags.size - 1):
        return 0.0, {"estimated": False, "why": "the best lag is beyond the search"}
    if rms[k] > 0.8 * at0:
        why = "the velocities fit the positions no better for a lag"
        return 0.0, {"estimated": False, "why": why, "rms_mps_at_0": at0}
    c0, c1, c2 = rms[k - 1], rms[k], rms[k + 1]
    den = c0 - 2 * c1 + c2
    frac = 0.5 * (c0 - c2) / den if den > 0 else 0.0
    lag = float(lags[k] + frac * (lags[1] - lags[0]))
    return lag, {
        "estimated": True,
        "lag_s": lag,
        "rms_mps": float(c1),
        "rms_mps_at_0": at0,
        "fixes": int(m.sum()),
    }
