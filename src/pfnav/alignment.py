"""Alignment of an IMU to its vehicle from the data: the mount's yaw from GNSS.

Roll and pitch of the mount come from gravity at a standstill
(:func:`pfnav.frames.roll_pitch_from_gravity`). Its yaw — how far the IMU's levelled x axis is
turned from the direction of travel — comes from driving: the levelled horizontal specific force
``f_h = (f_x, f_y)`` must, turned by the yaw ψ, match the vehicle's own horizontal acceleration
in its forward/right axes, ``a = (d|v|/dt + g·sin γ, |v|·dχ/dt)`` from the GNSS velocity (χ
the course, γ the grade from the climb rate: a level-mounted forward accelerometer reads the
grade's share of gravity, several times the accelerations of ordinary driving).
The least-squares rotation between the two planar point sets (Procrustes)::

    ψ = atan2(Σ (f_x a_right − f_y a_fwd), Σ (f_x a_fwd + f_y a_right))

over the moving epochs, both series mean-removed (the biases and the road's mean grade drop
out) and smoothed over ``smoothing_s``. Turns carry most of the information: the centripetal
acceleration is large and the grade does not enter the right axis.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import uniform_filter1d


def estimate_mount_yaw(
    t_imu: np.ndarray,
    f_level: np.ndarray,
    t_gnss: np.ndarray,
    vel_ned: np.ndarray,
    use: np.ndarray | None = None,
    min_speed_mps: float = 3.0,
    smoothing_s: float = 1.0,
) -> tuple[float, dict]:
    """The mount's yaw [deg] (see the module notes).

    Parameters
    ----------
    t_imu : (K,) array
        IMU times [s], on the GNSS clock.
    f_level : (K, 3) array
        Specific force [m/s²] in the levelled IMU frame (mount roll and pitch removed).
    t_gnss, vel_ned : (M,), (M, 3) arrays
        Fix times [s] and NED velocities [m/s].
    use : (M,) bool array, optional
        Fixes that may be used (e.g. not inside a test outage).

    Returns
    -------
    yaw_deg, info
        ``info`` has the number of epochs used and the correlation of the rotated force with
        the GNSS acceleration (how well the fit explains the data).
    """
    sp = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
    course = np.unwrap(np.arctan2(vel_ned[:, 1], vel_ned[:, 0]))
    # what a forward accelerometer aligned with the travel reads: the acceleration plus
    # gravity along the road's grade (the GNSS climb rate over the 3-D speed)
    grade_sin = -vel_ned[:, 2] / np.maximum(np.linalg.norm(vel_ned, axis=1), 0.1)
    a_fwd = np.gradient(sp, t_gnss) + 9.80665 * grade_sin
    a_right = sp * np.gradient(course, t_gnss)
    dt_imu = float(np.median(np.diff(t_imu)))
    n_imu = max(1, int(round(0.25 / dt_imu)))
    fx = np.interp(t_gnss, t_imu, uniform_filter1d(f_level[:, 0], n_imu))
    fy = np.interp(t_gnss, t_imu, uniform_filter1d(f_level[:, 1], n_imu))
    n_g = max(1, int(round(smoothing_s / float(np.median(np.diff(t_gnss))))))
    a_fwd, a_right, fx, fy = (uniform_filter1d(x, n_g) for x in (a_fwd, a_right, fx, fy))
    m = sp > min_speed_mps
    if use is not None:
        m &= use
    if m.sum() < 20:
        raise ValueError(f"only {int(m.sum())} moving fixes: too few to find the mount's yaw")
    x0, y0 = fx[m] - fx[m].mean(), fy[m] - fy[m].mean()
    af, ar = a_fwd[m] - a_fwd[m].mean(), a_right[m] - a_right[m].mean()
    yaw = math.atan2(np.sum(x0 * ar - y0 * af), np.sum(x0 * af + y0 * ar))
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.concatenate([c * x0 - s * y0, s * x0 + c * y0])
    ref = np.concatenate([af, ar])
    corr = float(np.corrcoef(rot, ref)[0, 1])
    return math.degrees(yaw), {"epochs": int(m.sum()), "correlation": corr}
