"""The main job: IMU and GNSS files in; solution, summary and figures out.

Used by ``pfnav run`` and ``pfnav demo``; a library user can call :func:`fuse` on arrays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pfnav.config import PfnavConfig
from pfnav.evaluate.metrics import coverage, rmse, truth_at
from pfnav.evaluate.outages import Outage, apply_outages, outage_metrics
from pfnav.filters.kalman import KalmanFilter
from pfnav.filters.particle import ParticleFilter, ParticleFilterSettings, run_filter, warm_up
from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
from pfnav.filters.sequential import SequentialFilter, initial_guess
from pfnav.io.fixes import read_fixes
from pfnav.io.tables import (
    InputError,
    Table,
    read_gnss,
    read_imu,
    read_truth,
    write_csv,
    write_json,
)
from pfnav.io.writers import (
    track_layers,
    write_geojson,
    write_kml,
    write_parquet,
    write_rtklib_pos,
)
from pfnav.models.along_track import GS_RELEASES, STATE_NAMES, AlongTrackModel
from pfnav.pipeline.types import FusionRun
from pfnav.sensors.noise import white_noise_density


def build_filter(
    cfg: PfnavConfig,
    model: AlongTrackModel | None = None,
    d0: float | None = None,
    v0: float | None = None,
    particles: int | None = None,
) -> SequentialFilter:
    """The filter ``cfg.filter.method`` names, on the model of ``cfg.model``."""
    model = model or AlongTrackModel.from_config(cfg.model)
    settings = ParticleFilterSettings.from_config(cfg.filter)
    if particles is not None:
        settings = replace(settings, particles=particles)
    method = cfg.filter.method
    if method == "pf":
        return ParticleFilter(model, settings, d0, v0)
    if method == "rbpf":
        return RaoBlackwellisedParticleFilter(model, settings, d0, v0)
    return KalmanFilter(model, method, cfg.filter.gnss_gate, d0, v0, cfg.filter.gnss_gate_release)


def fuse(
    cfg: PfnavConfig,
    imu_t: np.ndarray,
    acc_x: np.ndarray,
    gnss_t: np.ndarray,
    gnss_d: np.ndarray,
    gnss_std: np.ndarray | None = None,
    outages: list[Outage] | None = None,
    truth: dict[str, np.ndarray] | None = None,
    counts: dict | None = None,
) -> FusionRun:
    """Run the particle filter on arrays and score it against ``truth`` when given.

    Parameters
    ----------
    cfg : PfnavConfig
    imu_t, acc_x : ndarray
        IMU times (s, strictly increasing) and forward specific force (m/s²).
    gnss_t, gnss_d, gnss_std : ndarray
        GNSS times (s), along-track positions (m), optional standard deviations (m).
    outages : list of Outage
        Windows whose fixes are removed before filtering.
    truth : dict with "t" and "d" (and optionally "v", ...), or None
    counts : dict
        What the readers read and skipped, copied into the summary.
    """
    outages = outages or []
    if imu_t.size < 2:
        raise InputError("the IMU data has fewer than two usable samples")
    if gnss_t.size == 0:
        raise InputError("the GNSS data has no usable fixes")
    keep = apply_outages(gnss_t, outages, float(imu_t[-1]))
    model = AlongTrackModel.from_config(cfg.model)
    var = None if gnss_std is None else gnss_std[keep] ** 2
    d0, v0 = initial_guess(gnss_t[keep], gnss_d[keep])
    warm_up(lambda: build_filter(cfg, model, d0, v0, particles=4))
    wall0 = time.perf_counter()
    filt = build_filter(cfg, model, d0, v0)
    res = run_filter(
        filt, imu_t, acc_x, gnss_t[keep], gnss_d[keep], var, tuple(cfg.filter.snapshots_s)
    )
    wall = time.perf_counter() - wall0
    used = keep & (gnss_t >= imu_t[0]) & (gnss_t <= imu_t[-1])
    samples = dict(counts or {})
    samples.setdefault("imu", {})
    samples.setdefault("gnss", {})
    samples["imu"]["used"] = int(imu_t.size)
    samples["gnss"]["removed_by_outage"] = int((~keep).sum())
    samples["gnss"]["skipped"] = dict(samples["gnss"].get("skipped", {}))
    before = int((keep & (gnss_t < imu_t[0])).sum())
    after = int((keep & (gnss_t > imu_t[-1])).sum())
    if before:
        samples["gnss"]["skipped"]["before_first_imu_sample"] = before
    if after:
        samples["gnss"]["skipped"]["after_last_imu_sample"] = after
    samples["gnss"]["used"] = int(used.sum())
    duration = float(imu_t[-1] - imu_t[0])
    summary: dict = {
        "settings": cfg.model_dump(exclude={"simulation"}),
        "samples": samples,
        "duration_s": duration,
        "runtime_s": wall,  # filtering only: the kernels were compiled before the clock
        "real_time_factor": duration / wall if wall > 0 else float("inf"),
        "filter": cfg.filter.method,
        "resampling_steps": int(res.resampled.sum()),
        "min_ess": float(np.min(res.ess)),
        "gnss_gated": int(res.gated),
        "ukf_negative_pivots": int(res.negative_pivots),
        "gnss_outlier_releases": int(filt.gnss_state[GS_RELEASES]),
        "reseeds": list(getattr(filt, "reseeds", [])),
        # no standstill needed: the prior is centred on the first fixes, moving or not
        "start": {
            "method": "position and velocity: a robust line through the first 3 s of fixes",
            "t_s": float(imu_t[0]),
            "d0_m": filt.d_mean,
            "v0_mps": filt.v_mean,
            "sigma_d_m": cfg.model.prior_d_sigma,
            "sigma_v_mps": cfg.model.prior_v_sigma,
        },
    }
    run = FusionRun(res, gnss_t, gnss_d, keep, outages, summary, truth)
    if truth is not None:
        d_true = truth_at(res.t, truth["t"], truth["d"])
        ok = np.isfinite(d_true)
        err = res.mean[:, 0] - d_true
        summary["rmse_position_m"] = rmse(err[ok])
        if "v" in truth:
            v_err = res.mean[:, 1] - truth_at(res.t, truth["t"], truth["v"])
            summary["rmse_velocity_mps"] = rmse(v_err[ok])
        summary["coverage_2sigma_position"] = coverage(err[ok], res.std[ok, 0])
        summary["outages"] = [
            outage_metrics(res.t[ok], err[ok], o, float(gnss_t[0])) for o in outages
        ]
        run.truth_gnss_d = truth_at(gnss_t, truth["t"], truth["d"])
        gnss_err = gnss_d - run.truth_gnss_d
        summary["rmse_gnss_only_m"] = rmse(gnss_err[np.isfinite(gnss_err)])
    return run


def fuse_simulated(cfg: PfnavConfig, seed: int, outages: list[Outage]) -> FusionRun:
    """Simulate the drive of ``cfg.simulation`` with ``seed`` and fuse it, scored against its
    truth (the filter keeps its own seed, ``cfg.filter.seed``)."""
    from pfnav.sim.drive1d import simulate

    sim = simulate(cfg.simulation, seed)
    return fuse(cfg, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d, outages=outages, truth=sim.truth)


def _counts(tab: Table) -> dict:
    return {"read": tab.rows_read, "skipped": dict(tab.skipped)}


def run_files(
    cfg: PfnavConfig,
    imu_path: str | Path,
    gnss_path: str | Path,
    out_dir: str | Path,
    truth_path: str | Path | None = None,
    outages: list[Outage] | None = None,
    figures: bool = True,
) -> FusionRun:
    """Read the files, fuse, and write ``solution.csv``, ``summary.json`` and ``figures/``."""
    imu = read_imu(imu_path)
    gnss = read_gnss(gnss_path)
    truth = None
    if truth_path is not None:
        tt = read_truth(truth_path)
        truth = dict(tt.columns)
    counts = {"imu": _counts(imu), "gnss": _counts(gnss)}
    run = fuse(
        cfg,
        imu["t"],
        imu["acc_x"],
        gnss["t"],
        gnss["d"],
        gnss.columns.get("d_std"),
        outages,
        truth,
        counts,
    )
    run.summary["inputs"] = {
        "imu": str(imu_path),
        "gnss": str(gnss_path),
        "truth": None if truth_path is None else str(truth_path),
    }
    write_outputs(run, out_dir, figures=figures)
    return run


def write_outputs(run: FusionRun, out_dir: str | Path, figures: bool = True) -> None:
    """``solution.csv``, ``summary.json`` and (optionally) the four figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = run.result
    cols: dict[str, np.ndarray] = {"t": res.t}
    for j, name in enumerate(STATE_NAMES):
        cols[name] = res.mean[:, j]
        cols[f"{name}_std"] = res.std[:, j]
    cols["ess"] = res.ess
    geo = run.extra.get("geodetic")
    if geo is not None:
        cols["lat"], cols["lon"], cols["h"] = geo["lat"], geo["lon"], geo["h"]
    write_csv(out / "solution.csv", cols)
    write_parquet(out / "solution.parquet", cols)
    if geo is not None:
        sd = res.std[:, 0]
        write_rtklib_pos(
            out / "solution.pos",
            geo["t_gpst"],
            geo["lat"],
            geo["lon"],
            geo["h"],
            np.stack([sd, sd, sd], axis=1),
        )
        layers = track_layers(
            geo["fix_lat"],
            geo["fix_lon"],
            geo["t_gpst"],
            geo["lat"],
            geo["lon"],
            geo["outages_gpst"],
        )
        write_geojson(out / "track.geojson", layers)
        write_kml(out / "track.kml", layers)
    write_json(out / "summary.json", run.summary)
    if figures:
        from pfnav.report.figures import write_figures

        write_figures(run, out / "figures")


def parse_degrade(text: str | None) -> tuple[float, float] | None:
    """``SIGMA[:TAU]`` (m, s) of --gnss-degrade; TAU omitted or 0: white."""
    if text is None:
        return None
    try:
        parts = [float(p) for p in text.split(":")]
        sigma, tau = (parts + [0.0])[:2] if len(parts) in (1, 2) else (None, None)
    except ValueError:
        sigma = tau = None
    if sigma is None or not (0 < sigma < math.inf and 0 <= tau < math.inf):
        raise InputError(f"--gnss-degrade {text!r}: expected SIGMA[:TAU], e.g. 2 or 2:30")
    return sigma, tau


@dataclass
class AlongTrackLog:
    """A real log reduced to the along-track model: what :func:`fuse` takes, on the run's own
    time origin (``t0``, GPST s: the first IMU sample), and what the outputs need besides."""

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


def _without_windows(track, fixes, use: np.ndarray, cfg: PfnavConfig):
    """The along-track distance of the fixes the filter is fed, with nothing from inside the
    outage windows: across each window it grows by the trapezoid of the speeds at the fixes
    on either side (the fixes inside never reach it). That is not the path's true length, so
    after each window the fed distances and the truth's differ by what the window hid; the
    returned ``shift(t)`` [m] (that difference, held from the last fed fix at or before t)
    puts the truth into the fed frame — where the fed fixes are, on the map, is where the
    truth is. Entries inside the windows (never fed) are interpolated, for the plots."""
    from pfnav.nav.reduction import along_track

    fed = along_track(fixes.select(use), cfg.gnss, origin=track.origin) if not use.all() else track
    d_fed = np.interp(track.t, fed.t, fed.d)
    gap_shift = track.d[use] - fed.d

    def shift(t):
        k = np.searchsorted(fed.t, np.asarray(t, float), side="right") - 1
        return gap_shift[np.clip(k, 0, None)]

    # the fed fixes at which the shift steps (the first after each window)
    shift.steps = fed.t[1:][np.abs(np.diff(gap_shift)) > 0.0]
    return replace(track, d=d_fed), shift


def read_log(
    cfg: PfnavConfig,
    imu_path: str | Path,
    gnss_path: str | Path,
    truth_path: str | Path | None = None,
    span: tuple[float | None, float | None] | None = None,
    outages: list[Outage] | None = None,
) -> AlongTrackLog:
    """Read an IMU log and GNSS fixes and reduce them to the along-track model: the forward
    specific force (mount estimated or given), the along-track distance of the fixes, and
    the truth file's fixes on the same origin. ``span`` (from, to) [s from the first fix]
    keeps only that part of the logs, as if they had been cut there (the truth stays whole).
    The fixes inside ``outages`` reach neither the IMU's clock, the platform nor the mount."""
    from pfnav.nav.reduction import along_track, forward_specific_force
    from pfnav.pipeline.read import read_inputs

    log = read_inputs(cfg, imu_path, gnss_path, outages, span)
    imu, fixes, track = log.imu, log.fixes, log.track
    force = forward_specific_force(imu, track, cfg.imu, use=log.use, platform=log.platform)
    t0 = log.t0  # a run's own origin keeps float64 time steps exact
    track, shift = _without_windows(track, fixes, log.use, cfg)
    truth = None
    if truth_path is not None:
        tfix = read_fixes(truth_path, "auto")
        ttrack = along_track(tfix, cfg.gnss, origin=track.origin)
        # the truth's distance counted from the fixes' first epoch, not its own (a truth file
        # may begin before the fixes do: a log cut with --from, a reference that runs longer),
        # in the frame the fed fixes define (see _without_windows)
        d0 = float(np.interp(track.t[0], ttrack.t, ttrack.d))
        # the shift steps at the first fed fix after each window: a truth sample just before
        # each step keeps the scorer's interpolation from smearing it into the window
        steps = shift.steps
        tt = np.unique(np.concatenate([ttrack.t, steps - 1e-6, steps]))
        d_tt = np.interp(tt, ttrack.t, ttrack.d) - d0 - shift(tt)
        truth = {"t": tt - t0, "d": d_tt, "v": np.interp(tt, ttrack.t, ttrack.speed)}
    d_std = None
    if cfg.gnss.use_reported_std and fixes.std_enu_m is not None:
        # the along-track share of the reported horizontal sigmas
        d_std = np.sqrt(np.mean(fixes.std_enu_m[:, :2] ** 2, axis=1))
    counts, time_info = log.counts, log.time_info
    q = white_noise_density(imu.t, force.f_fwd)
    return AlongTrackLog(
        t0, imu.t - t0, force.f_fwd, track, fixes, d_std, truth, counts, time_info, force, q
    )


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


def log_model_settings(cfg: PfnavConfig, log: AlongTrackLog) -> tuple[PfnavConfig, dict]:
    """The along-track model the filter assumes on a real log, wherever ``[model]`` leaves a
    value unset: the accelerometer noise the log shows, the reduction's bias
    (:data:`REDUCTION_BIAS`), and a slow GNSS error no larger than the fixes' own reported
    sigma (a receiver that says 1 cm has no metre-level wander to carry; but at least
    :data:`REDUCTION_GNSS_FLOOR_M`). Returns the
    configuration and, per value, where it came from."""
    m = cfg.model
    given = m.model_fields_set
    upd, info = {}, {}
    if "acc_noise_density" not in given and np.isfinite(log.acc_noise_density):
        upd["acc_noise_density"] = log.acc_noise_density
        info["acc_noise_density"] = "estimated from the log"
    for k, v in REDUCTION_BIAS.items():
        if k not in given:
            upd[k] = v
            info[k] = "the along-track reduction's bias"
    if log.d_std is not None and "gnss_gm_sigma_m" not in given:
        reported = max(float(np.nanmedian(log.d_std)), REDUCTION_GNSS_FLOOR_M)
        if reported < m.gnss_gm_sigma_m:
            upd["gnss_gm_sigma_m"] = reported
            info["gnss_gm_sigma_m"] = "capped at the fixes' reported sigma (5 cm at least)"
    cfg = cfg.model_copy(update={"model": m.model_copy(update=upd)})
    out = {
        k: {"value": getattr(cfg.model, k), "source": info.get(k, "config or default")}
        for k in ("acc_noise_density", *REDUCTION_BIAS, "gnss_sigma_m", "gnss_gm_sigma_m")
    }
    return cfg, out


def degraded_inputs(
    cfg: PfnavConfig, log: AlongTrackLog, degrade_spec: tuple[float, float] | None, seed: int
) -> tuple[PfnavConfig, np.ndarray, np.ndarray | None]:
    """The fixes the filter is fed — the log's, or a seeded noisier copy (``--gnss-degrade``)
    — their σ, and the configuration that tells the filter what was done to them."""
    from pfnav.nav.reduction import degrade

    cfg, _ = log_model_settings(cfg, log)
    if degrade_spec is None:
        return cfg, log.track.d, log.d_std
    sigma, tau = degrade_spec
    d_in = degrade(log.track.d, log.track.t, sigma, tau, seed)
    # the fixes' reported sigmas no longer describe them; the filter is told the
    # degradation instead (white, or Gauss–Markov over a small white part)
    upd = (
        {"gnss_sigma_m": sigma}
        if tau <= 0
        else {
            "gnss_sigma_m": min(0.1 * sigma, cfg.model.gnss_sigma_m),
            "gnss_gm_sigma_m": sigma,
            "gnss_gm_tau_s": tau,
        }
    )
    return cfg.model_copy(update={"model": cfg.model.model_copy(update=upd)}), d_in, None


def run_logs(
    cfg: PfnavConfig,
    imu_path: str | Path,
    gnss_path: str | Path,
    out_dir: str | Path,
    truth_path: str | Path | None = None,
    outages: list[Outage] | None = None,
    degrade_spec: tuple[float, float] | None = None,
    degrade_seed: int = 0,
    figures: bool = True,
    span: tuple[float | None, float | None] | None = None,
) -> FusionRun:
    """A real drive: IMU log and GNSS fixes in, reduced to the along-track model, fused,
    scored against ``truth_path``'s fixes (the same reduction) when given; ``span`` cuts the
    logs (:func:`read_log`)."""
    log = read_log(cfg, imu_path, gnss_path, truth_path, span, outages)
    _, model_info = log_model_settings(cfg, log)
    cfg, d_in, d_std = degraded_inputs(cfg, log, degrade_spec, degrade_seed)
    track, fixes, t0 = log.track, log.fixes, log.t0
    run = fuse(
        cfg,
        log.imu_t,
        log.f_fwd,
        track.t - t0,
        d_in,
        d_std,
        outages,
        log.truth,
        log.counts,
    )
    run.summary["inputs"] = {
        "imu": str(imu_path),
        "gnss": str(gnss_path),
        "truth": None if truth_path is None else str(truth_path),
        "time_origin_gpst_s": t0,
    }
    run.summary["imu_time_base"] = log.time_info
    run.summary["model_settings"] = model_info
    run.summary["mount_rpy_deg"] = list(log.force.mount_rpy_deg)
    run.summary["mount_estimated"] = log.force.estimated
    # the fused along-track position back on the map: along the fixes' track
    import pymap3d

    d_hat = run.result.mean[:, 0]
    enu = [np.interp(d_hat, track.d, track.enu[:, j]) for j in range(3)]
    lat, lon, h = pymap3d.enu2geodetic(*enu, *track.origin)
    run.extra["geodetic"] = {
        "t_gpst": run.result.t + t0,
        "lat": np.asarray(lat),
        "lon": np.asarray(lon),
        "h": np.asarray(h),
        "fix_lat": fixes.lat_deg,
        "fix_lon": fixes.lon_deg,
        "outages_gpst": [o.window(float(track.t[0])) for o in outages or []],
    }
    run.summary["gnss_degrade"] = (
        None
        if degrade_spec is None
        else {"sigma_m": degrade_spec[0], "tau_s": degrade_spec[1], "seed": degrade_seed}
    )
    write_outputs(run, out_dir, figures=figures)
    return run
