"""The along-track model's front end (the start stage of ``--model along-track``): a sensor
log reduced to the paper's one axis — the forward specific force (mount estimated or
given), the fixes' along-track distance with nothing from inside the outage windows, the
truth in the same frame — and the model the filter assumes on it. pfnav's along-track CSVs
are that already and pass through."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import Outage
from pfnav.nav.reduction import (
    RW_LAGS_S,
    AccelerationError,
    acceleration_error,
    along_track,
    bridge_distance,
    degrade,
    forward_specific_force,
    speed_integral_rw,
)
from pfnav.pipeline.read import read_inputs
from pfnav.pipeline.types import GnssDegrade, Log
from pfnav.sensors.noise import fix_white_sigma, white_noise_density


@dataclass
class AlongTrackLog:
    """A log on the along-track model: what the filter takes, on the run's own time origin
    (``t0``, GPST s: the first IMU sample; 0 for a simulated log) — IMU times [s] and forward
    specific force [m/s²], fix times [s] and along-track distances [m] with their optional σ
    [m], the truth (``t``, ``d``, ``v`` …) — and what the outputs need besides: the fixes'
    track and the fixes (None for a simulated log), the counts, the IMU's time base, how the
    mount was found."""

    t0: float
    imu_t: np.ndarray
    f_fwd: np.ndarray
    track: object
    fixes: object
    d_std: np.ndarray | None
    truth: dict[str, np.ndarray] | None
    counts: dict
    time_info: dict
    force: object
    acc_noise_density: float = math.nan  # what the log shows (pfnav.sensors.noise) [m/s²/√Hz]
    gnss_t: np.ndarray | None = None  # the fixes' times on the run clock [s]
    gnss_d: np.ndarray | None = None  # their along-track distances [m]
    # the reduction's acceleration error read from the log (None: too few fixes to read it)
    acc_error: AccelerationError | None = None
    # the integrated-speed distance's random-walk density read from the log [m/√s] (None:
    # not a distance from speeds, or too little motion to read it)
    rw_density: float | None = None
    # per fix: the variance [m²] a gap before it leaves in the fed distance (_without_windows)
    gnss_jump: np.ndarray | None = None
    # the truth's distance carries the fixes' own integration error (it is the fixes, or the
    # same receiver's solution): it is then scored on the fixes' track (truth_shares_fixes)
    truth_on_track: bool = False


# a gap in the fed fixes: longer than this and than GAP_MIN_INTERVALS fix intervals [s]
GAP_MIN_S = 2.0
GAP_MIN_INTERVALS = 5
# the doubt left when the two readings of a gap agree: a share of its distance
BRIDGE_DOUBT = 0.01


def _without_windows(track, fixes, use: np.ndarray, cfg: PfnavConfig, lag: float):
    """The along-track distance of the fixes the filter is fed, with nothing from inside the
    outage windows, and what a gap in them leaves in doubt. Across a gap (a window, or fixes
    the receiver did not give) two readings of the distance disagree where the vehicle did
    something the ends do not show: the trapezoid of the speeds on either side (right at a
    steady speed, wrong across a stop: drive0708's 20 s windows 131 m for 188) and the arc
    their positions and courses span (:func:`pfnav.nav.reduction.bridge_distance`: right on
    a road, wrong on a walker's loop, 6 m for 18). The fed distance grows by their mean, and
    the first fix after the gap carries the variance of their half-difference (with
    :data:`BRIDGE_DOUBT` of the distance) for the filter's GNSS-error state, so that it
    takes the fix's frame as doubtful instead of calling the fix an outlier (``jump``, m²
    per fix). That is not the path's true length, so after each gap the fed distances and
    the truth's differ by what the gap hid; the returned ``shift(t)`` [m] (that difference,
    held from the last fed fix at or before t) puts the truth into the fed frame — where the
    fed fixes are, on the map, is where the truth is. Entries inside the windows (never
    fed) are interpolated, for the plots."""
    fed = (
        along_track(fixes.select(use), cfg.gnss, origin=track.origin, velocity_lag_s=lag)
        if not use.all()
        else track
    )
    jump_fed = np.zeros(fed.t.size)
    if fed.t.size > 2:
        step = np.diff(fed.t)
        gaps = np.flatnonzero(step > max(GAP_MIN_S, GAP_MIN_INTERVALS * float(np.median(step))))
        if gaps.size:
            inc = np.diff(fed.d)
            for j in gaps:
                trap = float(inc[j])
                ends = (fed.enu[j], fed.enu[j + 1], fed.vel_enu[j], fed.vel_enu[j + 1])
                arc = bridge_distance(*ends)
                inc[j] = 0.5 * (trap + arc)
                jump_fed[j + 1] = (0.5 * (trap - arc)) ** 2 + (BRIDGE_DOUBT * inc[j]) ** 2
            fed = replace(fed, d=np.concatenate([[0.0], np.cumsum(inc)]))
    d_fed = np.interp(track.t, fed.t, fed.d)
    jump = np.zeros(track.t.size)
    jump[np.flatnonzero(use)] = jump_fed
    gap_shift = track.d[use] - fed.d

    def shift(t):
        k = np.searchsorted(fed.t, np.asarray(t, float), side="right") - 1
        return gap_shift[np.clip(k, 0, None)]

    # the fed fixes at which the shift steps (the first after each window)
    shift.steps = fed.t[1:][np.abs(np.diff(gap_shift)) > 1e-9]
    return replace(track, d=d_fed), shift, jump


def _truth_along(cfg: PfnavConfig, tfix, track, shift, t0: float) -> dict[str, np.ndarray]:
    """The truth's fixes reduced the fixes' way, on their origin, in the fed frame: their
    distance integrated from their own velocities at the time those describe (the truth's
    own velocity lag, estimated from it: a reference from another receiver has its own)."""
    from pfnav.pipeline.read import fixes_velocity_lag

    lag, _ = fixes_velocity_lag(
        tfix, np.ones(len(tfix), bool), cfg.gnss.model_copy(update={"velocity_lag_s": None})
    )
    ttrack = along_track(tfix, cfg.gnss, origin=track.origin, velocity_lag_s=lag)
    # the truth's distance counted from the fixes' first epoch, not its own (a truth file may
    # begin before the fixes do: a log cut with --from, a reference that runs longer), in the
    # frame the fed fixes define (see _without_windows)
    d0 = float(np.interp(track.t[0], ttrack.t, ttrack.d))
    # the shift steps at the first fed fix after each window: a truth sample just before each
    # step keeps the scorer's interpolation from smearing it into the window
    steps = shift.steps
    tt = np.unique(np.concatenate([ttrack.t, steps - 1e-6, steps]))
    d_tt = np.interp(tt, ttrack.t, ttrack.d) - d0 - shift(tt)
    return {"t": tt - t0, "d": d_tt, "v": np.interp(tt, ttrack.t, ttrack.speed)}


# the truth shares the fixes' integration error when its distance departs from theirs by
# less than this share of the random walk's RMS over the run (an independent reference's
# departure is that walk itself: below a tenth of its RMS with a chance of about 1e-4)
SHARED_TRUTH_SHARE = 0.1
SHARED_TRUTH_ABS_M = 0.01  # ... or by less than a centimetre, whatever the walk


def truth_shares_fixes(
    t_fix: np.ndarray, d_fix: np.ndarray, truth: dict[str, np.ndarray], q: float | None
) -> bool:
    """Whether a truth's along-track distance carries the fixes' own integration error.

    A distance integrated from the fixes' speeds (random-walk density ``q`` [m/√s]) drifts
    from the path's length by e; a truth that is the same fixes (or the same receiver's
    solution: walk0827's NAV-PVT against its RTKLIB file, 0.5 mm) drifts with them, and its
    distance is then the fixes' track's, d + e; an independent reference's is the path's, d
    (a simulated drive's 0.05-0.11 m from the fixes' against the walk's 0.15 m RMS). Read
    at the times ``t_fix`` [s] and distances ``d_fix`` [m] of the fixes fed (outside the
    outage windows; the log's own, before any ``--gnss-degrade``): shared when their
    departure's RMS is below :data:`SHARED_TRUTH_SHARE` of ``q·√(T/2)``, the walk's RMS over
    the span T (``q`` the smaller of the density read from the log and the reported speeds':
    an over-declared speed σ would widen it), or below :data:`SHARED_TRUTH_ABS_M`."""
    if t_fix.size < 2:
        return False
    q = q if q is not None and q > 0.0 else 0.0
    diff = np.interp(t_fix, truth["t"], truth["d"], left=np.nan, right=np.nan) - d_fix
    ok = np.isfinite(diff)
    if ok.sum() < 2:
        return False
    span = float(t_fix[ok][-1] - t_fix[ok][0])
    rms = float(np.sqrt(np.mean((diff[ok] - diff[ok][0]) ** 2)))
    return rms <= SHARED_TRUTH_ABS_M or rms <= SHARED_TRUTH_SHARE * q * math.sqrt(span / 2.0)


def reduce_log(cfg: PfnavConfig, log: Log) -> AlongTrackLog:
    """A log on the along-track model (see the module notes). The fixes inside the outage
    windows (``log.use`` False) reach neither the mount nor the fed distances."""
    if log.along is not None:
        a = log.along
        return AlongTrackLog(
            0.0, a.imu_t, a.acc_x, None, None, a.d_std, a.truth, log.counts, {}, None,
            gnss_t=a.gnss_t, gnss_d=a.gnss_d,
        )  # fmt: skip
    imu, fixes, track = log.imu, log.fixes, log.track
    lag = log.vel_lag_s
    force = forward_specific_force(
        imu, track, cfg.imu, use=log.use, platform=log.platform, velocity_lag_s=lag
    )
    t0 = log.t0  # a run's own origin keeps float64 time steps exact
    # the distance from the speeds at the times they describe (the fixes' velocity lag)
    track = along_track(fixes, cfg.gnss, origin=track.origin, velocity_lag_s=lag)
    # the reduction's error against the fixes' speeds at the times they describe, on the
    # fixes outside the outage windows only
    acc_err = acceleration_error(imu.t - t0, force.f_fwd, track.t - t0 - lag, track.speed, log.use)
    rw = None
    if fixes.vel_enu_mps is not None and np.isfinite(fixes.vel_enu_mps).all():
        rw = speed_integral_rw(track, log.use)
        # the reading needs positions whose white jitter (2 σ_w² in every difference) is
        # small against what the walk grows to over the longest lag; where it is not (a
        # u-blox's 0.4 m against 0.016 m/√s: 0.32 m² against 0.008), the jitter's own
        # scatter sets the slope (a simulated 10 Hz drive read 1 m/√s) and the reported
        # speeds' figure stands
        u = log.use  # the fixes inside the windows reach none of the settings
        white, _ = fix_white_sigma(track.t[u], track.enu[u, :2], track.vel_enu[u, :2])
        q_rep = _speed_integral_density(fixes)
        if rw is not None and math.isfinite(white) and 2.0 * white**2 > q_rep**2 * RW_LAGS_S[-1]:
            rw = None
    track, shift, jump = _without_windows(track, fixes, log.use, cfg, lag)
    truth = None
    if log.truth_fixes is not None:
        truth = _truth_along(cfg, log.truth_fixes, track, shift, t0)
    d_std = None
    if cfg.gnss.use_reported_std and fixes.std_enu_m is not None:
        # the along-track share of the reported horizontal sigmas
        d_std = np.sqrt(np.mean(fixes.std_enu_m[:, :2] ** 2, axis=1))
    # on the fixes fed (inside a window the fed distance is an interpolation, not a fix)
    u = log.use
    q_walk = [x for x in (_speed_integral_density(fixes), rw) if x is not None and x > 0.0]
    shared = truth is not None and truth_shares_fixes(
        track.t[u] - t0, track.d[u], truth, min(q_walk) if q_walk else None
    )
    q = white_noise_density(imu.t, force.f_fwd)
    return AlongTrackLog(
        t0, imu.t - t0, force.f_fwd, track, fixes, d_std, truth, log.counts, log.time_info,
        force, q, track.t - t0, track.d, acc_err, rw, jump, shared,
    )  # fmt: skip


def read_log(
    cfg: PfnavConfig,
    imu_path: str | Path,
    gnss_path: str | Path,
    truth_path: str | Path | None = None,
    span: tuple[float | None, float | None] | None = None,
    outages: list[Outage] | None = None,
) -> AlongTrackLog:
    """Read a sensor log and its fixes (:func:`pfnav.pipeline.read.read_inputs`) and reduce
    them to the along-track model; ``span`` (from, to) [s from the first IMU sample] keeps only that
    part of the logs, as if they had been cut there (the truth stays whole)."""
    from pfnav.io.fixes import read_fixes

    log = read_inputs(cfg, imu_path, gnss_path, outages, span)
    if truth_path is not None:
        log.truth_fixes = read_fixes(truth_path, "auto")
    return reduce_log(cfg, log)


# The along-track model on a real log reads whatever its one axis cannot tell apart from a
# bias as bias: the share of gravity on a grade (1 deg: 0.17 m/s²), the vibration's slow
# part, the turn's lever on a mount a little off the forward axis. The paper's datasheet
# Gauss–Markov bias (0.0447 m/s² over 1000 s) is a sensor's; a reduction's wanders by a
# tenth of a m/s² over a minute (drive0708 and walk0827 alike), from a prior of ±0.3.
REDUCTION_BIAS = {
    "bias_sigma": 0.1,
    "bias_tau_s": 60.0,
    "prior_bias_low": -0.3,
    "prior_bias_high": 0.3,
}


# The along-track distance is the fixes' path length: its slow error is at least the
# reduction's (the path smoothed over [gnss] smoothing_s, a walker's sway), whatever the
# receiver says of its own fix.
REDUCTION_GNSS_FLOOR_M = 0.05


# A receiver's speed error when it reports none: the fit of its velocities to its positions'
# slope (drive0708, walk0827: 0.04 m/s, the RTKLIB sigmas 0.04–0.05 m/s)
DEFAULT_SPEED_SIGMA_MPS = 0.05


def _speed_integral_density(fixes) -> float | None:
    """The random-walk density [m/√s] of a distance integrated from the fixes' reported speeds
    (None when the distance is a smoothed track's arc length): the speeds' error, white from
    fix to fix with σ_s (the median reported horizontal velocity σ, else
    :data:`DEFAULT_SPEED_SIGMA_MPS`), integrated over fixes Δt apart, grows as σ_s·√(Δt·T)."""
    if fixes is None or fixes.vel_enu_mps is None or not np.isfinite(fixes.vel_enu_mps).all():
        return None
    sigma = DEFAULT_SPEED_SIGMA_MPS
    vs = fixes.vel_std_enu_mps
    if vs is not None and np.isfinite(vs[:, :2]).any():
        sigma = float(np.nanmedian(np.sqrt(np.mean(vs[:, :2] ** 2, axis=1))))
    dt = float(np.median(np.diff(fixes.t)))
    return max(sigma, 1e-3) * math.sqrt(dt)


def _speed_sigma(log: AlongTrackLog) -> float:
    """The fixes' speed σ [m/s]: the median reported horizontal velocity σ, else
    :data:`DEFAULT_SPEED_SIGMA_MPS`."""
    vs = None if log.fixes is None else log.fixes.vel_std_enu_mps
    if vs is not None and np.isfinite(vs[:, :2]).any():
        return float(np.nanmedian(np.sqrt(np.mean(vs[:, :2] ** 2, axis=1))))
    return DEFAULT_SPEED_SIGMA_MPS


def _reduction_error(m, log: AlongTrackLog) -> dict[str, tuple[float, str]]:
    """The model's acceleration-error values on a sensor log, each with its source: the bias
    state follows the reduction's error as the log shows it (:attr:`AlongTrackLog.acc_error`,
    a Gauss–Markov process: the road's grade, turns, the slow vibration), never slower or
    smaller than the sensor's own in-run bias the model's defaults describe; the error's
    white part at the window's scale, less the speeds' share (two speeds differenced over
    the window, σ_s·√2/T), is white acceleration noise added to the accelerometer's. Without
    enough fixes to read it, :data:`REDUCTION_BIAS`."""
    err = log.acc_error
    if err is None:
        why = "the along-track reduction's bias (too few fixes to read it from the log)"
        return {k: (v, why) for k, v in REDUCTION_BIAS.items()}
    out = {k: (REDUCTION_BIAS[k], "the along-track reduction's turn-on bias range")
           for k in ("prior_bias_low", "prior_bias_high")}  # fmt: skip
    src = "the reduction's error read from the log (forward specific force less d|v|/dt)"
    if err.sigma > m.bias_sigma:
        out["bias_sigma"] = (err.sigma, src)
        out["bias_tau_s"] = (max(err.tau_s, 2.0 * err.window_s), src)
    else:
        why = "the sensor's in-run bias (the default): the reduction's error is smaller"
        out["bias_sigma"] = (m.bias_sigma, why)
        out["bias_tau_s"] = (m.bias_tau_s, why)
    speed_share = math.sqrt(2.0) * _speed_sigma(log) / err.window_s
    white = math.sqrt(max(err.white**2 - speed_share**2, 0.0)) * math.sqrt(err.window_s)
    if np.isfinite(log.acc_noise_density) and white > log.acc_noise_density:
        out["acc_noise_density"] = (
            math.hypot(log.acc_noise_density, white),
            "estimated from the log: the sensor's noise and the reduction's white error",
        )
    return out


def log_model_settings(cfg: PfnavConfig, log: AlongTrackLog) -> tuple[PfnavConfig, dict]:
    """The along-track model the filter assumes on a sensor log, wherever ``[model]`` leaves
    a value unset: the accelerometer noise the log shows, the reduction's bias
    (:data:`REDUCTION_BIAS`), and a slow GNSS error no larger than the fixes' own reported
    sigma (a receiver that says 1 cm has no metre-level wander to carry; but at least
    :data:`REDUCTION_GNSS_FLOOR_M`) — a random walk from there when the distance is integrated
    from the fixes' speeds (:func:`_speed_integral_density`: the speeds' error integrated; a
    position's white-plus-Gauss–Markov error would weigh it as a position). Returns the
    configuration and, per value, where it came from. A simulated log keeps the
    configuration as it is."""
    if log.track is None:
        return cfg, {}
    m = cfg.model
    given = m.model_fields_set
    upd, info = {}, {}
    if "acc_noise_density" not in given and np.isfinite(log.acc_noise_density):
        # never below the sensor's own noise at rest ([allan], from pfnav allan)
        upd["acc_noise_density"] = max(log.acc_noise_density, cfg.allan.acc_noise_density)
        info["acc_noise_density"] = "estimated from the log"
        if cfg.allan.acc_noise_density > log.acc_noise_density:
            info["acc_noise_density"] = "the sensor's noise at rest ([allan])"
    for k, (v, why) in _reduction_error(m, log).items():
        if k not in given:
            if k == "acc_noise_density" and v < cfg.allan.acc_noise_density:
                continue  # the floor above stands
            upd[k] = v
            info[k] = why
    if log.d_std is not None and "gnss_gm_sigma_m" not in given:
        reported = max(float(np.nanmedian(log.d_std)), REDUCTION_GNSS_FLOOR_M)
        if reported < m.gnss_gm_sigma_m:
            upd["gnss_gm_sigma_m"] = reported
            info["gnss_gm_sigma_m"] = "capped at the fixes' reported sigma (5 cm at least)"
    q = _speed_integral_density(log.fixes)
    if q is not None and "gnss_rw_density" not in given:
        upd["gnss_rw_density"] = q
        info["gnss_rw_density"] = (
            "the distance is integrated from the fixes' speeds: its error a random walk of "
            "their speed sigma times sqrt(the fix interval)"
        )
        if log.rw_density is not None:
            # what the log shows of it: the integral against the positions' path length
            # (the speeds' errors are not white from fix to fix: drive0708 0.009 m/sqrt(s)
            # against 0.021 from its reported sigma), floored where that reading ends
            upd["gnss_rw_density"] = max(log.rw_density, 1e-3)
            info["gnss_rw_density"] = (
                "read from the log: the speed-integrated distance less the positions' path "
                "length, its variance growth over 1-32 s lags"
            )
    if "gnss_sigma_adapt" not in given:
        # a receiver's σ is its own word (RTKLIB's sdn/sde, NAV-PVT's hAcc: often off by a
        # factor); on a log the filters calibrate it from the fixes' innovations
        upd["gnss_sigma_adapt"] = True
        info["gnss_sigma_adapt"] = "on for a sensor log: the fixes' sigma is calibrated online"
    cfg = cfg.model_copy(update={"model": m.model_copy(update=upd)})
    out = {
        k: {"value": getattr(cfg.model, k), "source": info.get(k, "config or default")}
        for k in (
            "acc_noise_density",
            *REDUCTION_BIAS,
            "gnss_sigma_m",
            "gnss_gm_sigma_m",
            "gnss_rw_density",
            "gnss_sigma_adapt",
        )
    }
    return cfg, out


def degraded_inputs(
    cfg: PfnavConfig, log: AlongTrackLog, spec: GnssDegrade | None
) -> tuple[PfnavConfig, np.ndarray, np.ndarray | None]:
    """The model the filter assumes (:func:`log_model_settings`), the fixes it is fed — the
    log's, or a seeded noisier copy (``--gnss-degrade``) — and their σ; with a degradation
    the configuration tells the filter what was done to them."""
    cfg, _ = log_model_settings(cfg, log)
    if spec is None:
        return cfg, log.gnss_d, log.d_std
    sigma, tau = spec.sigma_m, spec.tau_s
    t_fix = log.track.t if log.track is not None else log.gnss_t
    d_in = degrade(log.gnss_d, t_fix, sigma, tau, spec.seed)
    # the fixes' reported sigmas no longer describe them; the filter is told the
    # degradation instead (white, or Gauss–Markov over a small white part)
    upd = (
        {"gnss_sigma_m": sigma}
        if tau <= 0
        else {
            "gnss_sigma_m": min(0.1 * sigma, cfg.model.gnss_sigma_m),
            "gnss_gm_sigma_m": sigma,
            "gnss_gm_tau_s": tau,
            # the degradation's Gauss–Markov error outweighs the speeds' random walk, and the
            # one state cannot be both
            "gnss_rw_density": 0.0,
        }
    )
    return cfg.model_copy(update={"model": cfg.model.model_copy(update=upd)}), d_in, None


# The along-track filter on a sensor log when neither --filter nor [filter] method names one.
# The reduction's acceleration error is fast (drive0708: a Gauss–Markov of 0.35 m/s² over 15 s,
# the road's grade) and the PF samples it: with 200 particles it starves (2 m fixes: coverage
# 0.73, 7 re-seeds; 2000 particles: 0.90), while given the scale factor the model is linear
# and Gaussian, so the RBPF's Kalman part carries the acceleration and the bias exactly (200
# particles: 0.96, none). A simulated log (the paper's scenario, pfnav's along-track CSVs)
# keeps [filter] method's default, the paper's PF.
SENSOR_LOG_METHOD = "rbpf"


def sensor_log(cfg: PfnavConfig, imu_path: str | Path | None) -> bool:
    """Whether a run's IMU file is a sensor log (reduced to the along-track model), not
    pfnav's own along-track CSV; False when its format cannot be told (the read says why)."""
    from pfnav.io.imu_logs import detect_imu_format
    from pfnav.io.tables import InputError

    if imu_path is None:
        return False
    try:
        fmt = cfg.imu.format if cfg.imu.format != "auto" else detect_imu_format(imu_path)
    except InputError:
        return False
    return fmt != "pfnav-csv"


def along_track_method(cfg: PfnavConfig, method: str | None, sensor: bool) -> tuple[str, str]:
    """The along-track filter a run takes and why: ``--filter`` (``method``), else ``[filter]
    method`` when the configuration sets it, else on a sensor log :data:`SENSOR_LOG_METHOD`
    and on a simulated one the default."""
    if method is not None:
        return method, f"--filter {method}"
    if "method" in cfg.filter.model_fields_set:
        return cfg.filter.method, f"[filter] method = {cfg.filter.method!r}"
    if sensor:
        return SENSOR_LOG_METHOD, (
            "the default on a sensor log: the reduction's acceleration error is linear and "
            "Gaussian given the scale factor, so only the scale factor is sampled"
        )
    return cfg.filter.method, "the default"
