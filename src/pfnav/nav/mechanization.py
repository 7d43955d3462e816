"""Strapdown inertial mechanization in the local-level north-east-down (NED) frame.

State of one navigator: the attitude quaternion ``q_nb`` (body forward-right-down → NED,
scalar first, ``v_ned = q_nb ⊗ v_frd ⊗ q_nb*``), the velocity ``vel_ned`` [m/s] and the
geodetic position ``llh`` (latitude [rad], longitude [rad], ellipsoidal height [m]).

One step takes the IMU's angle and velocity increments over the interval, ``dth_frd`` = ω·Δt
[rad] and ``dv_frd`` = f·Δt [m/s] (a sample is read as the mean rate over the interval that ends
at its time stamp), and applies, after Groves (2013) §5.4–5.5 and Savage (1998):

- the two-sample **coning** correction of the attitude increment,
  α = Δθ + (Δθ_prev × Δθ)/12, and the **sculling** and rotation corrections of the velocity
  increment, Δv + ½ Δθ × Δv + (Δθ_prev × Δv + Δv_prev × Δθ)/12 — the "equivalent
  higher-order scheme" that keeps a 100–200 Hz consumer IMU's integration error far below its
  sensor errors;
- the attitude update as exact quaternion rotations, body by α on the right and the
  local-level frame's own turn (Earth rate plus transport rate, ω_in Δt) on the left;
- the velocity update with normal gravity and the Coriolis and transport terms;
- the position update with the trapezoid of the old and new velocities over the radii of
  curvature (Groves eq. 5.56).

The kernels are compiled (numba, ``cache=True``) and come in two forms: one navigator over a
whole log (:func:`navigate`, free-inertial runs and tests) and a cloud of navigators stepped
together (:func:`mechanize_cloud`, the particle filters), each with its own bias corrections.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pfnav.nav.earth import earth_rate_ned, gravity_ned, radii, transport_rate_ned

# ---------------------------------------------------------------------------------------------
# quaternions and rotations (scalar-first, Hamilton product)


@njit(cache=True)
def q_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a ⊗ b of two scalar-first quaternions."""
    out = np.empty(4)
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    return out


@njit(cache=True)
def q_from_rotvec(r0: float, r1: float, r2: float) -> np.ndarray:
    """The unit quaternion of the rotation vector (r0, r1, r2) [rad]; a series below 1e-4 rad
    keeps it exact to rounding for the tiny rotations of one IMU interval."""
    ang2 = r0 * r0 + r1 * r1 + r2 * r2
    q = np.empty(4)
    if ang2 < 1e-8:
        # cos(x/2) and sin(x/2)/x to the fourth order
        q[0] = 1.0 - ang2 / 8.0 + ang2 * ang2 / 384.0
        k = 0.5 - ang2 / 48.0
    else:
        ang = math.sqrt(ang2)
        q[0] = math.cos(0.5 * ang)
        k = math.sin(0.5 * ang) / ang
    q[1] = k * r0
    q[2] = k * r1
    q[3] = k * r2
    return q


@njit(cache=True)
def q_to_dcm(q: np.ndarray) -> np.ndarray:
    """The rotation matrix C of a unit quaternion (``v_n = C @ v_b`` for ``q_nb``)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    c = np.empty((3, 3))
    c[0, 0] = w * w + x * x - y * y - z * z
    c[0, 1] = 2.0 * (x * y - w * z)
    c[0, 2] = 2.0 * (x * z + w * y)
    c[1, 0] = 2.0 * (x * y + w * z)
    c[1, 1] = w * w - x * x + y * y - z * z
    c[1, 2] = 2.0 * (y * z - w * x)
    c[2, 0] = 2.0 * (x * z - w * y)
    c[2, 1] = 2.0 * (y * z + w * x)
    c[2, 2] = w * w - x * x - y * y + z * z
    return c


@njit(cache=True)
def q_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``q_nb`` of the aerospace z-y-x Euler angles [rad] of body FRD in NED."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q = np.empty(4)
    q[0] = cr * cp * cy + sr * sp * sy
    q[1] = sr * cp * cy - cr * sp * sy
    q[2] = cr * sp * cy + sr * cp * sy
    q[3] = cr * cp * sy - sr * sp * cy
    return q


@njit(cache=True)
def euler_from_q(q: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw [rad] (z-y-x) of ``q_nb``; yaw in (−π, π]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(min(1.0, max(-1.0, s)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_from_q_array(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [rad] of an array of ``q_nb`` (..., 4) → (..., 3)."""
    w, x, y, z = np.moveaxis(np.asarray(q, float), -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def q_from_euler_array(rpy: np.ndarray) -> np.ndarray:
    """``q_nb`` (..., 4) of roll, pitch, yaw [rad] (..., 3)."""
    r, p, y = np.moveaxis(0.5 * np.asarray(rpy, float), -1, 0)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def dcm_from_q_array(q: np.ndarray) -> np.ndarray:
    """C_nb (..., 3, 3) of an array of ``q_nb`` (..., 4)."""
    w, x, y, z = np.moveaxis(np.asarray(q, float), -1, 0)
    return np.stack(
        [
            np.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z], -1),
        ],
        axis=-2,
    )


# ---------------------------------------------------------------------------------------------
# one mechanization step


@njit(cache=True)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def mechanize_step(
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    dth: np.ndarray,
    dv: np.ndarray,
    dth_prev: np.ndarray,
    dv_prev: np.ndarray,
    dt: float,
) -> None:
    """Advance one navigator (``q`` (4,), ``vel`` NED (3,), ``llh`` (3,)) in place over ``dt``
    [s] with the body increments ``dth`` [rad] and ``dv`` [m/s] (FRD) and the previous
    interval's increments for the coning and sculling corrections (zeros at the start)."""
    # coning-corrected attitude increment and sculling/rotation-corrected velocity increment
    c0, c1, c2 = _cross(dth_prev[0], dth_prev[1], dth_prev[2], dth[0], dth[1], dth[2])
    a0 = dth[0] + c0 / 12.0
    a1 = dth[1] + c1 / 12.0
    a2 = dth[2] + c2 / 12.0
    r0, r1, r2 = _cross(dth[0], dth[1], dth[2], dv[0], dv[1], dv[2])
    s0, s1, s2 = _cross(dth_prev[0], dth_prev[1], dth_prev[2], dv[0], dv[1], dv[2])
    u0, u1, u2 = _cross(dv_prev[0], dv_prev[1], dv_prev[2], dth[0], dth[1], dth[2])
    dvb0 = dv[0] + 0.5 * r0 + (s0 + u0) / 12.0
    dvb1 = dv[1] + 0.5 * r1 + (s1 + u1) / 12.0
    dvb2 = dv[2] + 0.5 * r2 + (s2 + u2) / 12.0

    lat, lon, h = llh[0], llh[1], llh[2]
    vn, ve, vd = vel[0], vel[1], vel[2]
    wie0, wie1, wie2 = earth_rate_ned(lat)
    wen0, wen1, wen2 = transport_rate_ned(lat, h, vn, ve)
    g0, g1, g2 = gravity_ned(lat, h)

    # velocity: the body increment turned into NED with the interval's mean attitude — the
    # body's turn is in the rotation term above, the local-level frame's turn (ω_in) is
    # −½ (ω_in Δt) × (C Δv) (Groves eq. 5.84)
    c = q_to_dcm(q)
    n0 = c[0, 0] * dvb0 + c[0, 1] * dvb1 + c[0, 2] * dvb2
    n1 = c[1, 0] * dvb0 + c[1, 1] * dvb1 + c[1, 2] * dvb2
    n2 = c[2, 0] * dvb0 + c[2, 1] * dvb1 + c[2, 2] * dvb2
    m0, m1, m2 = _cross(wie0 + wen0, wie1 + wen1, wie2 + wen2, n0, n1, n2)
    k0, k1, k2 = _cross(2.0 * wie0 + wen0, 2.0 * wie1 + wen1, 2.0 * wie2 + wen2, vn, ve, vd)
    vel[0] = vn + n0 - 0.5 * dt * m0 + (g0 - k0) * dt
    vel[1] = ve + n1 - 0.5 * dt * m1 + (g1 - k1) * dt
    vel[2] = vd + n2 - 0.5 * dt * m2 + (g2 - k2) * dt

    # attitude: body rotation on the right, the local-level frame's turn on the left
    qb = q_from_rotvec(a0, a1, a2)
    qn = q_from_rotvec(-(wie0 + wen0) * dt, -(wie1 + wen1) * dt, -(wie2 + wen2) * dt)
    qq = q_mul(qn, q_mul(q, qb))
    norm = math.sqrt(qq[0] ** 2 + qq[1] ** 2 + qq[2] ** 2 + qq[3] ** 2)
    for i in range(4):
        q[i] = qq[i] / norm

    # position: trapezoid of the old and new velocities
    h_new = h - 0.5 * dt * (vd + vel[2])
    r_n, _ = radii(lat)
    lat_new = lat + 0.5 * dt * (vn / (r_n + h) + vel[0] / (r_n + h_new))
    _, r_e_old = radii(lat)
    _, r_e_new = radii(lat_new)
    lon_new = lon + 0.5 * dt * (
        ve / ((r_e_old + h) * math.cos(lat)) + vel[1] / ((r_e_new + h_new) * math.cos(lat_new))
    )
    llh[0] = lat_new
    llh[1] = lon_new
    llh[2] = h_new


@njit(cache=True)
def navigate(
    t: np.ndarray,
    w_frd: np.ndarray,
    f_frd: np.ndarray,
    q0: np.ndarray,
    vel0_ned: np.ndarray,
    llh0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Free-inertial navigation over a whole log.

    Parameters
    ----------
    t : (K,) array
        Sample times [s]; the state at ``t[0]`` is the initial one.
    w_frd, f_frd : (K, 3) arrays
        Angular rate [rad/s] and specific force [m/s²] in body FRD, each the mean over the
        interval ending at its time (the first row is not used).
    q0, vel0_ned, llh0 : arrays
        Initial ``q_nb``, NED velocity [m/s] and latitude, longitude [rad], height [m].

    Returns
    -------
    q_nb (K, 4), vel_ned (K, 3), llh (K, 3)
    """
    k_n = t.size
    q_out = np.empty((k_n, 4))
    v_out = np.empty((k_n, 3))
    p_out = np.empty((k_n, 3))
    q = q0.copy()
    vel = vel0_ned.copy()
    llh = llh0.copy()
    dth_prev = np.zeros(3)
    dv_prev = np.zeros(3)
    q_out[0] = q
    v_out[0] = vel
    p_out[0] = llh
    for k in range(1, k_n):
        dt = t[k] - t[k - 1]
        dth = w_frd[k] * dt
        dv = f_frd[k] * dt
        mechanize_step(q, vel, llh, dth, dv, dth_prev, dv_prev, dt)
        dth_prev = dth
        dv_prev = dv
        q_out[k] = q
        v_out[k] = vel
        p_out[k] = llh
    return q_out, v_out, p_out


@njit(cache=True)
def mechanize_cloud(
    q: np.ndarray,
    vel: np.ndarray,
    llh: np.ndarray,
    w_frd: np.ndarray,
    f_frd: np.ndarray,
    w_prev: np.ndarray,
    f_prev: np.ndarray,
    bias_g: np.ndarray,
    bias_a: np.ndarray,
    dt: float,
    dt_prev: float,
) -> None:
    """Advance N navigators (``q`` (N, 4), ``vel`` (N, 3), ``llh`` (N, 3)) in place by one IMU
    sample, each with its own gyro and accelerometer bias corrections ``bias_g`` [rad/s] and
    ``bias_a`` [m/s²] (N, 3), applied to this and the previous sample (``w_prev``, ``f_prev``
    over ``dt_prev``; ``dt_prev`` = 0 at the start turns the corrections off)."""
    dth = np.empty(3)
    dv = np.empty(3)
    dth_p = np.empty(3)
    dv_p = np.empty(3)
    for i in range(q.shape[0]):
        for j in range(3):
            dth[j] = (w_frd[j] - bias_g[i, j]) * dt
            dv[j] = (f_frd[j] - bias_a[i, j]) * dt
            dth_p[j] = (w_prev[j] - bias_g[i, j]) * dt_prev
            dv_p[j] = (f_prev[j] - bias_a[i, j]) * dt_prev
        mechanize_step(q[i], vel[i], llh[i], dth, dv, dth_p, dv_p, dt)
