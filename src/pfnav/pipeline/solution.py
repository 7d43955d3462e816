"""The solution stage: each model's filter result as the one table every run ends in
(:class:`~pfnav.pipeline.types.Solution`), with the track on the map where the log has one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pymap3d

from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import fix_status
from pfnav.filters.ins import describe_filter
from pfnav.models.along_track import STATE_NAMES
from pfnav.models.strapdown import (
    KIND_DOPPLER,
    KIND_NAMES,
    KIND_POS_H,
    KIND_POS_V,
    KIND_PR,
    KIND_VEL_H,
    KIND_VEL_V,
)
from pfnav.pipeline.consistency import consistency, gnss_sigma_factor, trailing_nis
from pfnav.pipeline.filtering import sample_counts
from pfnav.pipeline.score import (
    score_strapdown,
    shifted_truth,
    smoothed_error,
    window_max,
)
from pfnav.pipeline.types import (
    Fixes3D,
    FusionRun,
    GeoTrack,
    InsSolution,
    Log,
    RunRequest,
    Solution,
)


def _columns_along_track(res) -> dict[str, np.ndarray]:
    cols: dict[str, np.ndarray] = {"t": res.t}
    for j, name in enumerate(STATE_NAMES):
        cols[name] = res.mean[:, j]
        cols[f"{name}_std"] = res.std[:, j]
    cols["ess"] = res.ess
    return cols


def solution_along_track(
    run: FusionRun, alog, error: np.ndarray | None = None, smoothed: bool = True
) -> Solution:
    """The along-track solution: run time [s], each state with its σ, the ESS; on a sensor
    log (``alog.track`` set) the fused distance along the fixes' track (``d_track``: d plus
    the share of the fixes' own integration error the track holds) put back on the map (its
    σ as each axis's). With a smoother, ``Solution.smoothed`` is the same table of
    the smoothed states."""
    res = run.result
    cols = _columns_along_track(res)
    if run.on_track:
        # the distance along the fixes' track: d with the share of the GNSS-error state the
        # track holds (pfnav.models.along_track.track_share), the position on a sensor log
        # (NaN from a smoother that does not give it: the PF's)
        has = res.track_mean.size == res.t.size
        cols["d_track"] = res.track_mean if has else np.full(res.t.size, np.nan)
        cols["d_track_std"] = res.track_std if has else np.full(res.t.size, np.nan)
    t_first = float(run.gnss_t[0])
    windows = [o.window(t_first) for o in run.outages]
    track, t0 = None, 0.0
    if alog is not None and alog.track is not None:
        path, t0 = alog.track, alog.t0
        d_hat, sd = run.mapped()
        enu = [np.interp(d_hat, path.d, path.enu[:, j]) for j in range(3)]
        lat, lon, h = (np.asarray(a) for a in pymap3d.enu2geodetic(*enu, *path.origin))
        cols["lat"], cols["lon"], cols["h"] = lat, lon, h
        track = GeoTrack(
            res.t + t0,
            lat,
            lon,
            h,
            np.stack([sd, sd, sd], axis=1),
            alog.fixes.lat_deg,
            alog.fixes.lon_deg,
            [(a + t0, b + t0) for a, b in windows],
            mode=f"along-track {run.summary['filter']} fused with GNSS",
        )
    sol = Solution("along-track", cols, run.summary, t0, track, windows, error, run)
    if error is not None and run.on_track:
        sol.error_std = run.position(res)[1]  # the σ the score judged it by, not a column's
    fixes = {
        "t": run.gnss_t,
        "d": run.gnss_d,
        "status": fix_status(run.gnss_kept, run.gnss_t, res.t),
    }
    if run.truth is not None and run.truth_gnss_d is not None:
        fixes["error_m"] = run.gnss_d - run.truth_gnss_d  # each fix's own, along the track
    if run.fix_nis is not None:
        # the consistency monitor's, per fix (NaN: not offered to the filter)
        fixes["nis"], fixes["sigma_factor"] = run.fix_nis, run.fix_sigma_factor
    if track is not None:
        # the distances the filter was fed (degraded, with --gnss-degrade) on the map, on
        # the track the solution is put on
        enu = [np.interp(run.gnss_d, path.d, path.enu[:, j]) for j in range(3)]
        f_lat, f_lon, _ = pymap3d.enu2geodetic(*enu, *path.origin)
        fixes["lat"], fixes["lon"] = np.asarray(f_lat), np.asarray(f_lon)
    sol.extra["fixes"] = fixes
    if smoothed and run.smoothed is not None:
        as_run = replace(run, result=run.smoothed, smoothed=None)
        sol.smoothed = solution_along_track(as_run, alog, smoothed_error(run), smoothed=False)
        if sol.smoothed.track is not None:
            sol.smoothed.track.mode = f"along-track {run.summary['filter']}, RTS-smoothed"
    return sol


def solution_strapdown(
    sol: InsSolution,
    fixes: Fixes3D,
    fed: Fixes3D,
    t0: float,
    windows: list[tuple[float, float]],
    summary: dict,
    error: np.ndarray | None = None,
    status: np.ndarray | None = None,
) -> Solution:
    """The 3-D solution: run time and GPST [s], geodetic and ENU position about the first fix
    (lat, lon [deg], h [m]) with sigmas and the north–east covariance ``cov_ne`` [m²], NED
    velocity, attitude [deg], biases, ESS; the track
    with the fixes ``fixes`` (the log's) and ``fed`` (what the filter was given, for the
    figures); ``windows`` on the run clock [s]; ``status`` each fed fix's
    (:func:`pfnav.evaluate.outages.fix_status`, for ``fixes.csv``)."""
    origin = tuple(float(v) for v in (*np.degrees(fixes.llh[0, :2]), fixes.llh[0, 2]))
    lat_deg, lon_deg = np.degrees(sol.llh[:, 0]), np.degrees(sol.llh[:, 1])
    e, n_, u = pymap3d.geodetic2enu(lat_deg, lon_deg, sol.llh[:, 2], *origin)
    sd = sol.std
    cols = {
        "t": sol.t,
        "t_gpst": sol.t + t0,
        "lat": lat_deg,
        "lon": lon_deg,
        "h": sol.llh[:, 2],
        "e": e,
        "n": n_,
        "u": u,
        "e_std": sd[:, 1],
        "n_std": sd[:, 0],
        "u_std": sd[:, 2],
        # the north–east covariance [m²]: with n_std and e_std, the 2-D 95 % region
        "cov_ne": sol.cov_ne if sol.cov_ne is not None else np.zeros(sol.t.size),
    }
    for j, a in enumerate("ned"):
        cols[f"vel_{a}"] = sol.vel_ned[:, j]
        cols[f"vel_{a}_std"] = sd[:, 3 + j]
    for j, a in enumerate(("roll", "pitch", "yaw")):
        cols[a] = np.degrees(sol.rpy[:, j])
    # ψ is the NED attitude error; its down component is the heading's, the level ones the tilt's
    cols["tilt_n_std"] = np.degrees(sd[:, 6])
    cols["tilt_e_std"] = np.degrees(sd[:, 7])
    cols["yaw_std"] = np.degrees(sd[:, 8])
    for j, a in enumerate("xyz"):
        cols[f"ba_{a}"] = sol.bias_acc[:, j]
        cols[f"ba_{a}_std"] = sd[:, 9 + j]
    for j, a in enumerate("xyz"):
        cols[f"bg_{a}_dps"] = np.degrees(sol.bias_gyro[:, j])
        cols[f"bg_{a}_std_dps"] = np.degrees(sd[:, 12 + j])
    if sol.info["time_offset_s"] is not None:
        cols["imu_time_offset_s"] = sol.time_offset
    cols["ess"] = sol.ess
    if sol.range_weight is not None:
        # each satellite's pseudorange weight over time, a share of its full weight
        for j, name in enumerate(sol.satellites):
            cols[f"weight_{name}"] = sol.range_weight[:, j]
    if sol.multipath is not None:
        # each satellite's weight against multipath over time: the share of the bank's
        # navigators (weighted) that hold it in multipath
        for j, name in enumerate(sol.satellites):
            cols[f"multipath_{name}"] = sol.multipath[:, j]
    if sol.sigma_factor is not None:
        # the learnt σ factors √λ̂ of each aiding kind, and the position's and velocity's NIS
        # per dof over the monitor's trailing window with the rows it is over (0: none)
        for kd, name in enumerate(KIND_NAMES):
            if kd in (KIND_PR, KIND_DOPPLER) and not sol.nis[:, kd, 1].any():
                continue  # a loosely coupled run has no satellites' rows
            cols[f"{name}_sigma_scale"] = sol.sigma_factor[:, kd]
        pos = sol.nis[:, KIND_POS_H] + sol.nis[:, KIND_POS_V]
        cols["nis_pos"], cols["nis_pos_dof"] = trailing_nis(sol.t, pos)
        vel = sol.nis[:, KIND_VEL_H] + sol.nis[:, KIND_VEL_V]
        cols["nis_vel"], cols["nis_vel_dof"] = trailing_nis(sol.t, vel)
    track = GeoTrack(
        cols["t_gpst"],
        lat_deg,
        lon_deg,
        cols["h"],
        np.stack([sd[:, 1], sd[:, 0], sd[:, 2]], axis=1),
        np.degrees(fixes.llh[:, 0]),
        np.degrees(fixes.llh[:, 1]),
        [(a + t0, b + t0) for a, b in windows],
        vel_enu_mps=sol.vel_ned[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0]),
        vel_std_enu_mps=np.stack([sd[:, 4], sd[:, 3], sd[:, 5]], axis=1),
        mode=f"strapdown INS/GNSS, {summary['filter']}",
    )
    fe, fn, _ = pymap3d.geodetic2enu(
        np.degrees(fed.llh[:, 0]), np.degrees(fed.llh[:, 1]), fed.llh[:, 2], *origin
    )
    out = Solution("strapdown", cols, summary, t0, track, windows, error, sol)
    out.extra["fed_fix_enu"] = np.stack([fe, fn], axis=1)
    out.extra["fixes"] = {
        "t": fed.t,
        "lat": np.degrees(fed.llh[:, 0]),
        "lon": np.degrees(fed.llh[:, 1]),
        "h": fed.llh[:, 2],
        "e": fe,
        "n": fn,
        "status": np.ones(fed.t.size, np.int8) if status is None else status,
    }
    return out


def strapdown_summary(
    cfg: PfnavConfig,
    ins,
    info: dict,
    req: RunRequest,
    runtime: float,
    duration: float,
    compile_s: float = 0.0,
) -> dict:
    """The 3-D run's ``summary.json`` before scoring: settings, inputs, the start, the counts;
    ``duration`` [s] the log's, ``runtime`` [s] the filter's without the kernels'
    compilation, ``compile_s`` [s] that compilation (0 once numba's cache holds them)."""
    out = {
        "model": "strapdown",
        "filter": req.method or "ekf",
        "coupling": req.coupling,
        "filter_description": describe_filter(req.method or "ekf", ins.info["particles"]),
        "states": ins.info["states"],
        "imu_time_offset_s": {
            "configured": cfg.imu.time_offset_s,
            "estimated_residual": ins.info["time_offset_s"],
        },
        "aiding": {
            "nhc": cfg.strapdown.nhc,
            "zupt": cfg.strapdown.zupt,
            "gnss_velocity": cfg.strapdown.gnss_velocity,
            "gnss_vertical_velocity": info.get("gnss_vertical_velocity"),
        },
        "inputs": req.paths(),
        "particles": ins.info["particles"],
        "runtime_s": runtime,
        "compile_s": compile_s,
        "real_time_factor": float(duration / max(runtime, 1e-9)),
        "counts": ins.counts,
        "alignment": ins.info,
        "mount_rpy_deg": info["mount_rpy_deg"],
        "mount_estimate": info["mount_estimate"],
        "gnss_gm_sigma_m": ins.info["gnss_gm_sigma_m"],
        "imu_noise": ins.info["imu_noise"],
        "lever_arm": ins.info["lever_arm"],
        "imu_time_base": info["imu_time_base"],
        "time_origin_gpst_s": info["time_origin_gpst_s"],
        "gnss_degrade": None if req.degrade is None else req.degrade.summary(),
        "gnss_downweighted": ins.counts["gnss_downweighted"],
        "gnss_sigma_factor": gnss_sigma_factor(ins),
        "multipath": ins.info.get("multipath"),
        "range_weights": ins.info.get("range_weights"),
        "consistency": consistency(ins, ins.counts["gnss_downweighted"]),
    }
    if info.get("gnss_vertical_velocity", "measured") != "measured":
        # its σ the sentinel: its NIS says nothing of the receiver
        out["consistency"].pop("gnss_vel_v", None)
    return out


def strapdown_solution(
    cfg: PfnavConfig,
    log: Log,
    req: RunRequest,
    start,
    ins,
    info: dict,
    fixes,
    fed,
    runtime: float,
    compile_s: float = 0.0,
) -> Solution:
    """The 3-D run's score and solution: ``start`` (:class:`~pfnav.pipeline.start_strapdown.
    InsStart`) and ``ins`` (its :class:`~pfnav.pipeline.types.InsSolution`) over the log,
    ``info`` the frames' (:func:`~pfnav.pipeline.start_strapdown.sensor_frames`), ``fixes``
    the fixes read and ``fed`` those the filter took (degraded, or the same), ``runtime`` [s]
    the filter's."""
    t = start.t
    t_first = float(fixes.t[0]) if log.t_first_fix is None else log.t_first_fix - log.t0
    summary = strapdown_summary(cfg, ins, info, req, runtime, float(t[-1] - t[0]), compile_s)
    summary["samples"] = sample_counts(log.counts, start.keep, fixes.t, t)
    err_h = None
    err_s = None
    truth = log.truth_fixes
    if truth is not None and req.truth_offset == "estimate":
        truth, summary["truth_offset"] = shifted_truth(truth, fed, start.keep, log.t0)
    if truth is not None:
        err_h, scores = score_strapdown(ins, truth, log.t0, req.outages, t_first, fed)
        summary.update(scores)
        if ins.smoothed is not None:
            err_s, sm = score_strapdown(ins.smoothed, truth, log.t0, req.outages, t_first)
            summary["smoothed"] = {
                k: sm[k]
                for k in (
                    "rmse_position_m",
                    "rmse_velocity_mps",
                    "coverage_95_position",
                    "coverage_95_position_split",
                )
                if k in sm
            }
            for o, m in zip(req.outages, summary["outages"], strict=True):
                if not m.get("not_scored"):
                    m["smoothed_max_error_m"] = window_max(ins.t, err_s, o, t_first)
    windows = [o.window(t_first) for o in req.outages]
    summary["outage_windows_s"] = [list(w) for w in windows]
    status = fix_status(start.keep, fed.t, t)
    sol = solution_strapdown(ins, fixes, fed, log.t0, windows, summary, err_h, status)
    if ins.smoothed is not None:
        sol.smoothed = solution_strapdown(
            ins.smoothed, fixes, fed, log.t0, windows, summary, err_s, status
        )
        sol.smoothed.track.mode = f"strapdown INS/GNSS, {summary['filter']}, RTS-smoothed"
    return sol
