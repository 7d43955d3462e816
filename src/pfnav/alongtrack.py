"""The 1-D reduction of a real drive for the paper's along-track model.

- Along-track distance from the GNSS fixes: the integral of the fixes' 3-D speed where they
  carry velocities (RTKLIB, NAV-PVT), else the arc length of the track smoothed over
  ``smoothing_s`` — never the raw arc length of noisy fixes, which grows with their noise.
- The forward specific force: the IMU mapped to body forward-right-down, the mount's roll and
  pitch removed (from a static period, or given), its yaw removed (least squares of the
  GNSS along-track acceleration on the levelled horizontal specific force, or given).
- ``degrade``: a seeded, noisier copy of the along-track fixes — the along-track component of
  an isotropic horizontal error, white or Gauss–Markov — to turn an RTK log into an outage
  test while the untouched fixes score it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from pfnav.config import GnssConfig, ImuConfig
from pfnav.frames import axis_map, geodetic_to_enu, roll_pitch_from_gravity, rotation_rpy
from pfnav.io.records import GnssFixes, ImuSamples
from pfnav.io.tables import InputError
from pfnav.sensors.gauss_markov import simulate_gauss_markov


@dataclass
class AlongTrack:
    """Along-track series of a set of fixes: times (GPST s), distance (m), speed (m/s), and
    the ENU track (m, about the first fix) it follows."""

    t: np.ndarray
    d: np.ndarray
    speed: np.ndarray
    enu: np.ndarray
    origin: tuple[float, float, float]


def along_track(fixes: GnssFixes, cfg: GnssConfig, origin=None) -> AlongTrack:
    """Along-track distance of ``fixes`` (see the module notes)."""
    if len(fixes) < 2:
        raise InputError(f"{fixes.source}: fewer than two usable GNSS fixes")
    origin = origin or (
        float(fixes.lat_deg[0]),
        float(fixes.lon_deg[0]),
        float(fixes.h_m[0]),
    )
    enu = geodetic_to_enu(fixes.lat_deg, fixes.lon_deg, fixes.h_m, origin)
    t = fixes.t
    if fixes.vel_enu_mps is not None:
        speed = np.linalg.norm(fixes.vel_enu_mps, axis=1)
    else:
        dt = float(np.median(np.diff(t)))
        win = max(5, int(round(cfg.smoothing_s / dt)) | 1)
        if win >= t.size:
            win = (t.size - 1) | 1 if t.size > 5 else 0
        smooth = savgol_filter(enu, win, 2, axis=0) if win >= 5 else enu
        speed = np.linalg.norm(np.gradient(smooth, t, axis=0), axis=1)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    return AlongTrack(t, d, speed, enu, origin)


def degrade(d: np.ndarray, t: np.ndarray, sigma: float, tau: float, seed: int) -> np.ndarray:
    """``d`` plus a seeded error of σ ``sigma`` (m): white when ``tau`` ≤ 0, else first-order
    Gauss–Markov with correlation time ``tau`` (s)."""
    rng = np.random.default_rng(seed)
    if tau <= 0:
        return d + sigma * rng.standard_normal(d.size)
    return d + simulate_gauss_markov(t, sigma, tau, rng)


@dataclass
class ForwardForce:
    """The forward specific force and how the mount was found."""

    t: np.ndarray
    f_fwd: np.ndarray
    mount_rpy_deg: tuple[float, float, float]
    estimated: dict


def forward_specific_force(imu: ImuSamples, track: AlongTrack, cfg: ImuConfig) -> ForwardForce:
    """Map the IMU to FRD, remove the mount, and return the forward specific force (m/s²)."""
    m = axis_map(cfg.axes)
    f = imu.f_m_s2 @ m.T
    estimated: dict = {}
    speed_at_imu = np.interp(imu.t, track.t, track.speed)
    at_rest = speed_at_imu < cfg.static_speed_mps
    roll, pitch = cfg.mount_roll_deg, cfg.mount_pitch_deg
    if roll is None or pitch is None:
        if at_rest.sum() < 50:
            raise InputError(
                f"{imu.source}: no static period to level the IMU from (GNSS speed below "
                f"{cfg.static_speed_mps} m/s); give mount_roll_deg and mount_pitch_deg"
            )
        r_est, p_est = roll_pitch_from_gravity(f[at_rest])
        estimated.update(roll_deg=r_est, pitch_deg=p_est, static_samples=int(at_rest.sum()))
        roll = r_est if roll is None else roll
        pitch = p_est if pitch is None else pitch
    # the mount's rotation takes IMU axes to the vehicle's: f_vehicle = R f_imu (row vectors:
    # f @ Rᵀ); roll and pitch first, then the yaw found on the levelled axes
    r_rp = rotation_rpy(roll, pitch, 0.0)
    f_level = f @ r_rp.T
    yaw = cfg.mount_yaw_deg
    if yaw is None:
        acc = np.gradient(track.speed, track.t)
        acc = savgol_filter(acc, min(9, (acc.size - 1) | 1), 2) if acc.size >= 9 else acc
        a_gnss = np.interp(imu.t, track.t, acc)
        moving = ~at_rest
        # mean-removed least squares: the forward axis is cosψ·x + sinψ·y of the levelled IMU
        fx = f_level[moving, 0] - f_level[moving, 0].mean()
        fy = f_level[moving, 1] - f_level[moving, 1].mean()
        aa = a_gnss[moving] - a_gnss[moving].mean()
        c, *_ = np.linalg.lstsq(np.stack([fx, fy], axis=1), aa, rcond=None)
        yaw = float(np.degrees(np.arctan2(-c[1], c[0])))
        estimated["yaw_deg"] = yaw
    r_y = rotation_rpy(0.0, 0.0, yaw)
    f_vehicle = f_level @ r_y.T
    return ForwardForce(imu.t, f_vehicle[:, 0], (float(roll), float(pitch), float(yaw)), estimated)
