"""Frames: IMU axis mapping and mount rotation (sensor → body forward-right-down), and
geodetic → local east-north-up through pymap3d.

Rotation convention: ``R_frd_from_x`` maps a vector in frame x to FRD, ``v_frd = R @ v_x``.
A mount rotation (roll φ, pitch θ, yaw ψ; z-y-x order, degrees) describes the IMU's axes in
the vehicle's FRD frame, so ``f_vehicle = R(φ, θ, ψ) @ f_imu``.
"""

from __future__ import annotations

import math

import numpy as np
import pymap3d
from numba import njit


def axis_map(spec: str) -> np.ndarray:
    """The matrix of an axis mapping such as ``"-x,+y,-z"``: FRD forward, right, down as
    signed sensor axes. Raises ValueError on anything else."""
    parts = [p.strip().lower() for p in spec.split(",")]
    if len(parts) != 3:
        raise ValueError(f"axis map {spec!r}: three comma-separated axes, e.g. '-x,+y,-z'")
    m = np.zeros((3, 3))
    used = set()
    for row, p in enumerate(parts):
        sign = -1.0 if p.startswith("-") else 1.0
        ax = p.lstrip("+-")
        if ax not in ("x", "y", "z") or ax in used:
            raise ValueError(f"axis map {spec!r}: each of x, y, z once, with a sign")
        used.add(ax)
        m[row, "xyz".index(ax)] = sign
    return m


def rotation_rpy(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """R = Rz(ψ)·Ry(θ)·Rx(φ) (aerospace z-y-x order), angles in degrees."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def roll_pitch_from_gravity(f_frd: np.ndarray) -> tuple[float, float]:
    """Roll and pitch (deg) of an FRD frame from the mean specific force at rest (which points
    up: −g along the down axis when level)."""
    fx, fy, fz = np.mean(f_frd, axis=0)
    roll = np.degrees(np.arctan2(-fy, -fz))
    pitch = np.degrees(np.arctan2(fx, np.hypot(fy, fz)))
    return float(roll), float(pitch)


def geodetic_to_enu(
    lat_deg: np.ndarray, lon_deg: np.ndarray, h_m: np.ndarray, origin: tuple[float, float, float]
) -> np.ndarray:
    """East-north-up (K, 3) in metres about ``origin`` (lat°, lon°, h m), WGS-84."""
    e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, h_m, *origin)
    return np.stack([e, n, u], axis=1)


def static_mask(
    t: np.ndarray,
    f: np.ndarray,
    w: np.ndarray | None,
    window_s: float,
    f_std_max: float,
    w_std_max: float,
) -> np.ndarray:
    """Samples inside windows where every axis' moving standard deviation of the specific
    force and of the angular rate stays below the thresholds (m/s², rad/s): the vehicle
    stands. Per axis, not of the norm: a smooth start changes the forward axis by the
    acceleration but |f| only by a²/2g."""
    dt = float(np.median(np.diff(t)))
    n = max(3, int(round(window_s / dt)))
    kernel = np.ones(n) / n

    def moving_std(x: np.ndarray) -> np.ndarray:
        out = np.zeros(x.shape[0])
        for j in range(x.shape[1]):  # three axes, not samples
            # the log's own first and last values continue it: zeros would look like motion
            c = np.pad(x[:, j] - x[:, j].mean(), (n // 2, n - 1 - n // 2), mode="edge")
            m = np.convolve(c, kernel, mode="valid")
            m2 = np.convolve(c * c, kernel, mode="valid")
            out = np.maximum(out, np.sqrt(np.clip(m2 - m * m, 0.0, None)))
        return out

    ok = moving_std(f) < f_std_max
    if w is not None:
        ok &= moving_std(w) < w_std_max
    return ok


@njit(cache=True)
def trailing_static(
    f: np.ndarray, w: np.ndarray, n: int, f_std_max: float, w_std_max: float, skip: int
) -> np.ndarray:
    """:func:`static_mask` from the past alone, for a stream: per sample ``skip …`` of the
    arrays, whether every axis' standard deviation of the specific force [m/s²] and the
    angular rate [rad/s] over the ``n`` samples *ending* there stays below the thresholds.
    A window that reaches before the arrays' first sample repeats it (the arrays must then
    begin at the log's first sample). Each flag is a function of its window's values only,
    so a log cut into blocks (with ``n − 1`` samples of the block before) gets the same
    flags to the last digit."""
    k = f.shape[0]
    out = np.zeros(max(k - skip, 0), np.bool_)
    for i in range(skip, k):
        quiet = True
        for x, limit in ((f, f_std_max), (w, w_std_max)):
            for a in range(3):
                m = 0.0
                for j in range(i - n + 1, i + 1):
                    m += x[max(j, 0), a]
                m /= n
                v = 0.0
                for j in range(i - n + 1, i + 1):
                    d = x[max(j, 0), a] - m
                    v += d * d
                if math.sqrt(v / n) >= limit:
                    quiet = False
                    break
            if not quiet:
                break
        out[i - skip] = quiet
    return out
