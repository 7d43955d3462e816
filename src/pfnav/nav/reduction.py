"""The 1-D reduction of a real drive for the paper's along-track model.

- Along-track distance from the GNSS fixes: the integral of the fixes' 3-D speed where they
  carry velocities (RTKLIB, NAV-PVT; projected on the direction of travel where slow, so that
  a standstill's velocity noise adds no distance: :func:`track_speed`), else the arc length
  of the track smoothed over ``smoothing_s`` — never the raw arc length of noisy fixes,
  which grows with their noise.
- The forward specific force: the IMU mapped to body forward-right-down and the mount removed
  (given, or estimated in motion from the specific force against the GNSS acceleration:
  :func:`pfnav.nav.alignment.estimate_mount`; no standstill needed).
- ``degrade``: a seeded, noisier copy of the along-track fixes — the along-track component of
  an isotropic horizontal error, white or Gauss–Markov — to turn an RTK log into an outage
  test while the untouched fixes score it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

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
        sd = None if fixes.vel_std_enu_mps is None else fixes.vel_std_enu_mps[:, :2]
        ok = sd is not None and np.isfinite(sd).any() and np.nanmedian(sd) > 0
        speed = track_speed(t, vel, float(np.nanmedian(sd)) if ok else DEFAULT_VEL_SIGMA_MPS)
    else:
        dt = float(np.median(np.diff(t)))
        win = max(5, int(round(cfg.smoothing_s / dt)) | 1)
        if win >= t.size:
            win = (t.size - 1) | 1 if t.size > 5 else 0
        from scipy.signal import savgol_filter  # (scipy.signal takes 0.8 s to import)

        smooth = savgol_filter(enu, win, 2, axis=0) if win >= 5 else enu
        vel = np.gradient(smooth, t, axis=0)
        velocity_lag_s = 0.0
        speed = np.linalg.norm(vel, axis=1)
    d = _speed_integral(t - velocity_lag_s, speed, t)
    return AlongTrack(t, d - d[0], speed, enu, origin, vel)


def bridge_distance(
    enu_a: np.ndarray, enu_b: np.ndarray, vel_a: np.ndarray, vel_b: np.ndarray
) -> float:
    """The along-track distance [m] between two fixes with nothing known between them, from
    their positions: the chord from ``enu_a`` to ``enu_b`` [m, ENU] lengthened as an arc of
    constant curvature through the course change Δψ between their horizontal velocities
    ``vel_a``, ``vel_b`` [m/s, ENU]: chord · (Δψ/2) / sin(Δψ/2). Exact on a straight road
    and on a circular bend whatever the speeds did (a stop inside the gap included); short
    of the path where it wound or turned back (a walker's loop: 6 m for 18). Below 0.5 m/s
    on either side the course is the noise's, and the chord stands."""
    chord = float(np.linalg.norm(np.asarray(enu_b, float) - np.asarray(enu_a, float)))
    va, vb = np.asarray(vel_a, float)[:2], np.asarray(vel_b, float)[:2]
    sa, sb = float(np.hypot(*va)), float(np.hypot(*vb))
    if not (sa > BRIDGE_MIN_SPEED_MPS and sb > BRIDGE_MIN_SPEED_MPS):
        return chord
    half = 0.5 * math.acos(float(np.clip(np.dot(va, vb) / (sa * sb), -1.0, 1.0)))
    return chord * half / math.sin(half) if half > 1e-6 else chord


BRIDGE_MIN_SPEED_MPS = 0.5
DIRECTION_WINDOW_S = 2.0  # the neighbours whose mean velocity gives the direction of travel
DEFAULT_VEL_SIGMA_MPS = 0.05  # a receiver's Doppler velocity per axis, where none is reported
SLOW_PER_SIGMA = 10.0  # slower than this many velocity sigmas, |v| is the noise's as much


def track_speed(t: np.ndarray, vel: np.ndarray, vel_sigma_mps: float) -> np.ndarray:
    """The speed along the direction of travel [m/s] of reported velocities ``vel`` (K, 3)
    [m/s] with noise ``vel_sigma_mps`` per axis. The norm |v| of a noisy velocity is biased
    upwards by the noise, by about σ²/|v| in motion but by 1.6 σ at a standstill (a car
    standing with 0.05 m/s per axis reads 0.08 m/s: 1 m of distance every 12 s, which a city
    drive's stops add up to metres the filter did not expect). Where the neighbours' mean
    speed (over ``DIRECTION_WINDOW_S``, the sample itself left out) is under
    ``SLOW_PER_SIGMA`` σ, the velocity is projected on their mean's direction instead, which
    its own noise did not set: the noise's zero mean, and the distance's error the random
    walk the model carries. Faster, |v| (its bias under σ/10; the projection would drop a
    walker's sway, which the forward accelerometer reads as along-track). In the first and
    last second the window's edge repeats the end sample, whose own noise then enters the
    direction a little (a few centimetres of distance at most)."""
    speed = np.linalg.norm(vel, axis=1)
    n = max(3, int(round(DIRECTION_WINDOW_S / float(np.median(np.diff(t))))) | 1)
    if t.size < n + 1:
        return speed
    around = uniform_filter1d(vel, n, axis=0, mode="nearest") * n - vel  # the others' sum
    norm = np.linalg.norm(around, axis=1)
    u = around / np.where(norm > 0.0, norm, 1.0)[:, None]
    slow = (norm > 0.0) & (norm / (n - 1) < SLOW_PER_SIGMA * vel_sigma_mps)
    return np.where(slow, np.sum(vel * u, axis=1), speed)


# The lags [s] over which the integrated-speed distance is compared with the positions' path
# length: from a second (a few fixes: the positions' white noise is then a small, constant
# share) to half a minute (the random walk grows past it; longer, a receiver's slow position
# error would enter as if it were the speeds').
RW_LAGS_S = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)
# a path length of a standstill's position noise grows while nothing moves; a walker's
# 1 m/s moves 0.25 m between 4 Hz fixes, many times an RTK fix's noise
RW_MIN_SPEED_MPS = 0.5


def speed_integral_rw(track: AlongTrack, use: np.ndarray | None = None) -> float | None:
    """The random-walk density [m/√s] of the along-track distance integrated from the fixes'
    speeds, read from the log: the distance less the positions' own path length (the sum of
    the chords between fixes, which carries the positions' white error but no integration),
    differenced over the lags :data:`RW_LAGS_S` while moving, has a variance q²·L + c (c: the
    positions' white error, twice over); q² is the slope of a least-squares line through the
    robust variances (median of the squared deviations / 0.455, the χ²₁ median: a slip of
    the receiver does not set it), over the lags with 100 pairs at least. None with fewer
    than three such lags. (A distance
    made from the positions' slope, not reported speeds, is not this integral: the caller's
    to tell.)"""
    if track.t.size < 200:
        return None
    step = np.linalg.norm(np.diff(track.enu, axis=0), axis=1)
    s_pos = np.concatenate([[0.0], np.cumsum(step)])
    r = track.d - s_pos
    ok = track.speed > RW_MIN_SPEED_MPS
    if use is not None:
        ok &= use
    dt = float(np.median(np.diff(track.t)))
    lags, variances = [], []
    for lag in RW_LAGS_S:
        k = int(round(lag / dt))
        if k < 1 or k >= r.size:
            continue
        # pairs k fixes apart, both moving and used, every fix between them too (no gap)
        bad = np.concatenate([[0], np.cumsum(~ok)])
        clean = (bad[k + 1 :] - bad[: -k - 1]) == 0
        span = (track.t[k:] - track.t[:-k]) < 1.5 * k * dt
        sel = clean & span
        if sel.sum() < 100:
            continue
        inc = (r[k:] - r[:-k])[sel]
        inc = inc - np.median(inc)
        lags.append(k * dt)
        variances.append(float(np.median(inc**2) / 0.454936))
    if len(lags) < 3:
        return None
    slope = np.polyfit(np.array(lags), np.array(variances), 1)[0]
    return math.sqrt(max(slope, 0.0))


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


@dataclass
class AccelerationError:
    """The along-track acceleration error of a reduction — the forward specific force less
    the fixes' d|v|/dt — as a first-order Gauss–Markov process (what the along-track model's
    bias state must follow), fitted to the residual's autocorrelation.

    ``sigma`` [m/s²] and ``tau_s`` [s]: the Gauss–Markov part; ``mean`` [m/s²]: the residual's
    mean (the turn-on bias and the mount's share of gravity); ``white`` [m/s²]: the rest of
    the residual's σ over one window (the accelerometer's and the speeds' white errors, not a
    bias); ``window_s`` [s], ``windows``: the windows it was read on."""

    sigma: float
    tau_s: float
    mean: float
    white: float
    window_s: float
    windows: int

    def summary(self) -> dict:
        return {
            "sigma_mps2": self.sigma,
            "tau_s": self.tau_s,
            "mean_mps2": self.mean,
            "white_mps2": self.white,
            "window_s": self.window_s,
            "windows": self.windows,
            "method": "forward specific force less the fixes' d|v|/dt over windows; "
            "Gauss-Markov fitted to the autocorrelation at lags of one window and more",
        }


ACC_ERROR_WINDOW_S = 1.0  # the residual's window: seconds of IMU mean against Δ|v|/T
ACC_ERROR_MIN_WINDOWS = 60  # fewer: the fit is not made (a minute of fixes)
ACC_ERROR_MAX_LAG_S = 120.0  # the longest lag fitted: two outages' worth


def acceleration_error(
    imu_t: np.ndarray,
    f_fwd: np.ndarray,
    t_speed: np.ndarray,
    speed: np.ndarray,
    use: np.ndarray | None = None,
    window_s: float = ACC_ERROR_WINDOW_S,
) -> AccelerationError | None:
    """The reduction's acceleration error (:class:`AccelerationError`) from the log itself.

    On windows of ``window_s`` [s] between fixes (at times ``t_speed`` [s], the times their
    speeds describe), the mean of the forward specific force ``f_fwd`` [m/s²] (IMU times
    ``imu_t`` [s]) less the speed's change over the window divided by its length: the mean
    of the true acceleration over a window is exactly Δ|v|/T, so what is left is the mean of
    the reduction's error there — road grade (g·sin pitch), the turns a mount a little off
    the forward axis reads, the vibration's slow part, the bias. The windows do not overlap,
    so their white parts (accelerometer noise, the speeds' errors) are independent and enter
    the autocorrelation at lag 0 only: a Gauss–Markov ``A·σ_r²·exp(−lag/τ)`` fitted on lags of
    one window and more (least squares on a grid of τ, A in closed form) gives σ² = A·σ_r²
    and τ without them. ``use`` marks the fixes that may be read (not those inside a test
    outage); a window must hold two of them no further apart than it is long. None when
    fewer than :data:`ACC_ERROR_MIN_WINDOWS` windows can be read.
    """
    use = np.ones(t_speed.size, bool) if use is None else np.asarray(use, bool)
    t_s, v_s = t_speed[use], speed[use]
    if t_s.size < 3:
        return None
    # the fixes that start windows: walk through them, each window from one fix to the first
    # at least window_s later (so the window is the fixes' interval, whatever their rate)
    dt_fix = float(np.median(np.diff(t_s)))
    step = max(1, int(round(window_s / dt_fix)))
    i0 = np.arange(0, t_s.size - step, step)
    i1 = i0 + step
    t0, t1 = t_s[i0], t_s[i1]
    ok = (t1 - t0) <= 1.5 * step * dt_fix  # no gap (an outage, a lost receiver) inside
    ok &= (t0 >= imu_t[0]) & (t1 <= imu_t[-1])
    if ok.sum() < ACC_ERROR_MIN_WINDOWS:
        return None
    # the mean of f over [t0, t1] from the cumulative trapezoid of the IMU samples
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (f_fwd[1:] + f_fwd[:-1]) * np.diff(imu_t))])
    f_mean = (np.interp(t1, imu_t, cum) - np.interp(t0, imu_t, cum)) / (t1 - t0)
    r = f_mean - (v_s[i1] - v_s[i0]) / (t1 - t0)
    r = np.where(ok, r, np.nan)
    w = float(np.median((t1 - t0)[ok]))
    mean = float(np.nanmean(r))
    x = np.where(ok, r - mean, 0.0)
    var = float(np.mean(x[ok] ** 2))
    max_lag = max(2, min(int(ACC_ERROR_MAX_LAG_S / w), ok.sum() // 4))
    # the autocovariance over the pairs both of whose windows were read
    lags = np.arange(1, max_lag + 1)
    acov = np.empty(lags.size)
    okf = ok.astype(float)
    for j, k in enumerate(lags):
        pairs = float(np.sum(okf[:-k] * okf[k:]))
        acov[j] = np.sum(x[:-k] * x[k:]) / pairs if pairs > 0 else np.nan
    good = np.isfinite(acov)
    rho = acov[good] / var
    lag_s = lags[good] * w
    best = (np.inf, 0.0, w)
    for tau in np.geomspace(w, 1000.0, 200):
        shape = np.exp(-lag_s / tau)
        amp = float(np.clip(np.dot(shape, rho) / np.dot(shape, shape), 0.0, 1.0))
        cost = float(np.sum((rho - amp * shape) ** 2))
        if cost < best[0]:
            best = (cost, amp, tau)
    _, amp, tau = best
    sigma = math.sqrt(amp * var)
    white = math.sqrt(max(var - sigma * sigma, 0.0))
    return AccelerationError(sigma, float(tau), mean, white, w, int(ok.sum()))
