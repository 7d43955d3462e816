"""The 1-D reduction of a real drive for the paper's along-track model.

- Along-track distance from the GNSS fixes: the integral of the fixes' 3-D speed where they
  carry velocities (RTKLIB, NAV-PVT), else the arc length of the track smoothed over
  ``smoothing_s`` — never the raw arc length of noisy fixes, which grows with their noise.
- The forward specific force: the IMU mapped to body forward-right-down and the mount removed
  (given, or estimated in motion from the specific force against the GNSS acceleration:
  :func:`pfnav.nav.alignment.estimate_mount`; no standstill needed).
- ``degrade``: a seeded, noisier copy of the along-track fixes — the along-track component of
  an isotropic horizontal error, white or Gauss–Markov — to turn an RTK log into an outage
  test while the untouched fixes score it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.signal import savgol_filter

from pfnav.config import GnssConfig, ImuConfig
from pfnav.io.records import GnssFixes, ImuSamples
from pfnav.io.tables import InputError
from pfnav.nav.frames import axis_map, geodetic_to_enu, rotation_rpy
from pfnav.sensors.gauss_markov import simulate_gauss_markov


@dataclass
class AlongTrack:
    """Along-track series of a set of fixes: times (GPST s), distance (m), speed (m/s), the
    ENU track (m, about the first fix) it follows and its ENU velocity (m/s: the reported, or
    of the smoothed track)."""

    t: np.ndarray
    d: np.ndarray
    speed: np.ndarray
    enu: np.ndarray
    origin: tuple[float, float, float]
    vel_enu: np.ndarray


def _speed_integral(tau: np.ndarray, speed: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The integral [m] from ``tau[0]`` to each ``x`` of the speed [m/s] known at ``tau``
    (linear between samples, the end segments extended), exact for a piecewise-linear speed."""
    d = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tau))])
    j = np.clip(np.searchsorted(tau, x, side="right") - 1, 0, tau.size - 2)
    h = x - tau[j]
    slope = (speed[j + 1] - speed[j]) / (tau[j + 1] - tau[j])
    return d[j] + speed[j] * h + 0.5 * slope * h * h


def along_track(
    fixes: GnssFixes, cfg: GnssConfig, origin=None, velocity_lag_s: float = 0.0
) -> AlongTrack:
    """Along-track distance of ``fixes`` (see the module notes). ``velocity_lag_s`` [s]: how
    late the reported velocities are (:func:`pfnav.nav.alignment.velocity_lag`): a speed
    reported at t is the speed at t − L, so the distance is integrated on those times and read
    at the fixes' own (without it the distance lags the vehicle by L: 1.5 m at 12 m/s for
    drive0708's 0.13 s). Counted from the first fix (0 there); the track's slope has no lag."""
    if len(fixes) < 2:
        raise InputError(f"{fixes.source}: fewer than two usable GNSS fixes")
    origin = origin or (
        float(fixes.lat_deg[0]),
        float(fixes.lon_deg[0]),
        float(fixes.h_m[0]),
    )
    enu = geodetic_to_enu(fixes.lat_deg, fixes.lon_deg, fixes.h_m, origin)
    t = fixes.t
    if fixes.vel_enu_mps is not None and np.isfinite(fixes.vel_enu_mps).all():
        vel = fixes.vel_enu_mps
    else:
        dt = float(np.median(np.diff(t)))
        win = max(5, int(round(cfg.smoothing_s / dt)) | 1)
        if win >= t.size:
            win = (t.size - 1) | 1 if t.size > 5 else 0
        smooth = savgol_filter(enu, win, 2, axis=0) if win >= 5 else enu
        vel = np.gradient(smooth, t, axis=0)
        velocity_lag_s = 0.0
    speed = np.linalg.norm(vel, axis=1)
    d = _speed_integral(t - velocity_lag_s, speed, t)
    return AlongTrack(t, d - d[0], speed, enu, origin, vel)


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


CARRIED_LEVEL_WINDOW_S = 2.0  # a walker's accelerations average out over a few steps


def level_forward_axis(f_frd: np.ndarray, t: np.ndarray, window_s: float) -> np.ndarray:
    """The specific force [m/s²] along the platform's forward axis made horizontal at each
    sample: "up" is the mean specific force over ``window_s`` (gravity, where the platform's
    own accelerations average out), and the forward axis has its component along it removed.

    For a sensor carried in a hand, which tilts it by degrees as it walks: a fixed mount reads
    ~0.5 m/s² of gravity into the forward axis (walk0827: outage drift 29 and 34 m; levelled
    over 2 s, 10 and 8 m). Not for vehicles, whose accelerations last seconds and would be
    taken for tilt."""
    n = max(3, int(round(window_s / float(np.median(np.diff(t))))))
    up = uniform_filter1d(f_frd, n, axis=0, mode="nearest")
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    fwd = np.array([1.0, 0.0, 0.0]) - up[:, :1] * up  # x minus its share along up
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    return np.sum(f_frd * fwd, axis=1)


def forward_specific_force(
    imu: ImuSamples,
    track: AlongTrack,
    cfg: ImuConfig,
    use: np.ndarray | None = None,
    platform: str = "vehicle",
    velocity_lag_s: float = 0.0,
) -> ForwardForce:
    """Map the IMU to FRD, remove the mount (given, or estimated in motion:
    :func:`pfnav.nav.alignment.estimate_mount`) and return the forward specific force (m/s²);
    for a pedestrian the forward axis is levelled against the slowly varying gravity
    (:func:`level_forward_axis`). ``use`` marks the fixes the estimate may see (not those
    inside a test outage); ``velocity_lag_s`` [s]: how late the track's reported velocities
    are, so that they are set against the specific force of the moment they describe."""
    from pfnav.nav.alignment import forward_axis_yaw, mount_rotation

    f = imu.f_m_s2 @ axis_map(cfg.axes).T
    vel_ned = track.vel_enu[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
    t_vel = track.t - velocity_lag_s
    try:
        rpy, estimated = mount_rotation(
            imu.t,
            f,
            t_vel,
            vel_ned,
            cfg.mount_roll_deg,
            cfg.mount_pitch_deg,
            cfg.mount_yaw_deg,
            use,
        )
    except ValueError as e:
        raise InputError(f"{imu.source}: {e}") from None
    if cfg.mount_yaw_deg is None:
        # the along-track model reads the forward axis only: the yaw that explains the forward
        # acceleration on the levelled axes, not the one that also fits the turns
        f_level = f @ rotation_rpy(rpy[0], rpy[1], 0.0).T
        yaw = forward_axis_yaw(imu.t, f_level, t_vel, vel_ned, use=use)
        rpy = (rpy[0], rpy[1], yaw)
        estimated["forward_axis_yaw_deg"] = rpy[2]
    f_vehicle = f @ rotation_rpy(*rpy).T
    estimated = estimated or {}
    if platform == "pedestrian":
        estimated["forward_axis_levelled_over_s"] = CARRIED_LEVEL_WINDOW_S
        f_fwd = level_forward_axis(f_vehicle, imu.t, CARRIED_LEVEL_WINDOW_S)
        return ForwardForce(imu.t, f_fwd, rpy, estimated)
    return ForwardForce(imu.t, f_vehicle[:, 0], rpy, estimated)
