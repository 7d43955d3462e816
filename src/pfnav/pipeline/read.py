"""The read stage every run takes, whatever the model: every format to one
:class:`~pfnav.pipeline.types.Log`, with the counts of everything skipped.

For a sensor log: the IMU log and the GNSS fixes of any format, the fixes' quality filter,
a cut (``--from``/``--to``), the fixes' velocity, the outage windows' mask, the platform,
the IMU's clock, and the truth's fixes. pfnav's own simulated CSVs (``pfnav simulate``) are
a format like the others: they are along-track already, and the log carries their series.
The models' own front ends (the along-track reduction, the 3-D mount and axes) start from
the log."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from pfnav.config import PEDESTRIAN_LEVER_SIGMA_M, DefaultWarning, ImuConfig, PfnavConfig
from pfnav.evaluate.outages import Outage, apply_outages
from pfnav.gnss.ranges import keep_highest, range_measurements
from pfnav.gnss.spp import RAW_FORMATS, as_fixes, read_raw_gnss, single_point
from pfnav.io.fixes import read_fixes
from pfnav.io.imu_logs import detect_imu_format, read_imu_log
from pfnav.io.records import ImuSamples, cut_to_span
from pfnav.io.tables import (
    InputError,
    Table,
    check_input_file,
    read_gnss,
    read_imu,
    read_truth,
)
from pfnav.io.validate import check_overlap, validate_fixes, validate_imu
from pfnav.nav.alignment import align_imu_clock, resolve_platform, velocity_lag
from pfnav.nav.reduction import along_track
from pfnav.pipeline.types import AlongTrackSeries, Log, RunRequest


def check_inputs(req: RunRequest) -> None:
    """Every input file of the request exists, is a file and is not empty — checked before
    anything is read (:func:`pfnav.io.tables.check_input_file`)."""
    for p in (req.imu, req.gnss, req.truth):
        if p is not None:
            check_input_file(p)


def asked_method(cfg: PfnavConfig, req: RunRequest) -> tuple[str | None, str]:
    """The filter the user asked for and where: ``--filter``, else ``[filter] method`` when
    the configuration sets it; (None, "") when neither does (the model's default)."""
    if req.method is not None:
        return req.method, f"--filter {req.method}"
    if "method" in cfg.filter.model_fields_set:
        return cfg.filter.method, f"[filter] method = {cfg.filter.method!r}"
    return None, ""


def planned_model(cfg: PfnavConfig, req: RunRequest) -> str | None:
    """The model a run will take, known before its log is read, as
    :func:`pfnav.pipeline.run.choose_model` will choose it: ``--model``; pfnav's one-axis
    along-track CSV or ``--filter pf``/``ukf``: the along-track model; any other log the 3-D
    model. None when the IMU file's format cannot be told (the read says why)."""
    if req.model != "auto":
        return req.model
    try:
        fmt = cfg.imu.format if cfg.imu.format != "auto" else detect_imu_format(req.imu)
    except InputError:
        return None
    if fmt == "pfnav-csv" or asked_method(cfg, req)[0] in ("pf", "ukf"):
        return "along-track"
    return "strapdown"


def read_run(cfg: PfnavConfig, req: RunRequest) -> Log:
    """The log a run reads: pfnav's along-track CSVs or a sensor log with its fixes (and the
    truth's), whichever ``[imu] format`` names or the IMU file's first line shows."""
    check_inputs(req)
    fmt = cfg.imu.format
    if fmt == "auto":
        fmt = detect_imu_format(req.imu)
    if fmt == "pfnav-csv":
        if req.degrade is not None:
            raise InputError("--gnss-degrade needs GNSS fixes (e.g. an RTKLIB .pos file)")
        if req.span is not None and any(v is not None for v in req.span):
            raise InputError("--from/--to cut real logs; simulated CSVs are cut by hand")
        if cfg.gnss.format not in ("auto", "pfnav-csv"):
            raise InputError(
                f"{req.imu}: pfnav's along-track CSV goes with its gnss.csv, not with "
                f"--gnss-format {cfg.gnss.format}"
            )
        return read_along_track_csvs(req.imu, req.gnss, req.truth, cfg.imu)
    log = read_inputs(cfg, req.imu, req.gnss, req.outages, req.span)
    if req.truth is not None:
        log.truth_fixes = validate_fixes(read_fixes(req.truth, "auto", float(log.imu.t[0])))
        check_overlap(log.imu, log.truth_fixes, "truth")
        log.counts["truth"] = _record_counts(log.truth_fixes)
    return log


def _counts(tab: Table) -> dict:
    return {"read": tab.rows_read, "skipped": dict(tab.skipped)}


def _record_counts(rec) -> dict:
    return {"read": rec.rows_read, "used": len(rec), "skipped": dict(rec.skipped)}


def read_along_track_csvs(
    imu_path: str | Path,
    gnss_path: str | Path,
    truth_path: str | Path | None = None,
    cfg_imu: ImuConfig | None = None,
) -> Log:
    """pfnav's along-track CSVs: ``imu.csv`` (t, acc_x), ``gnss.csv`` (t, d [, d_std]) and
    the optional ``truth.csv`` (t, d [, v, a, b, S]), on their own clock [s]; ``cfg_imu``
    the ``[imu]`` settings (the longest gap bridged)."""
    cfg_imu = cfg_imu or ImuConfig()
    imu, gnss = read_imu(imu_path), read_gnss(gnss_path)
    # the IMU through the one validation layer: its gaps, a sensor that reads a constant
    acc = np.column_stack([imu["acc_x"], np.zeros((imu["acc_x"].size, 2))])
    samples = ImuSamples(imu["t"], acc, source=Path(imu_path), lines=imu.line_numbers)
    validate_imu(samples, cfg_imu.max_gap_s, gravity=False)
    inside = (gnss["t"] >= imu["t"][0]) & (gnss["t"] <= imu["t"][-1])
    if gnss.rows_used < 2:  # too few to fuse wherever they lie: not a matter of clocks
        raise InputError(
            f"{gnss_path}: {gnss.rows_used} usable fix{'es' if gnss.rows_used != 1 else ''} "
            "in the file (a run needs at least two)"
        )
    if inside.sum() < 2:
        raise InputError(
            f"{gnss_path}: {int(inside.sum())} of its fixes (t {gnss['t'][0]:g}–"
            f"{gnss['t'][-1]:g} s) fall inside the IMU's time in {imu_path} "
            f"({imu['t'][0]:g}–{imu['t'][-1]:g} s)"
        )
    truth = None
    if truth_path is not None:
        tt = read_truth(truth_path)
        if not ((tt["t"] <= imu["t"][-1]) & (tt["t"] >= imu["t"][0])).any():
            raise InputError(
                f"{truth_path}: the truth (t {tt['t'][0]:g}–{tt['t'][-1]:g} s) lies outside "
                f"the IMU's time in {imu_path} ({imu['t'][0]:g}–{imu['t'][-1]:g} s)"
            )
        truth = dict(tt.columns)
        truth_counts = _counts(tt)
    series = AlongTrackSeries(
        imu["t"],
        imu["acc_x"],
        gnss["t"],
        gnss["d"],
        gnss.columns.get("d_std"),
        truth,
        Path(imu_path),
    )
    counts = {"imu": _counts(imu), "gnss": _counts(gnss)}
    if truth is not None:
        counts["truth"] = truth_counts
    return Log(counts, along=series)


def read_inputs(
    cfg: PfnavConfig,
    imu_path: str | Path,
    gnss_path: str | Path,
    outages: list[Outage] | None = None,
    span: tuple[float | None, float | None] | None = None,
) -> Log:
    """Read an IMU log and its GNSS fixes onto one clock (see the module notes). Nothing
    from inside ``outages`` (windows from the first fix) reaches the platform or the clock.

    Raises
    ------
    InputError
        A file that cannot be read, or too little inside the cut or the quality filter."""
    lever = cfg.strapdown.lever_arm()
    if lever["source"] != "config":
        # the files cannot say where the antenna sits: one line, not silence
        # (the command line shows it as one line after a run that ends well)
        warnings.warn(
            f"[strapdown] lever_arm_frd_m not given: the antenna is taken at the IMU, "
            f"0 ± {lever['sigma_m']:g} m per axis ({PEDESTRIAN_LEVER_SIGMA_M:g} m on a "
            "walker; summary.json lever_arm); give it if it is known",
            DefaultWarning,
            stacklevel=2,
        )
    imu, time_info = read_imu_log(imu_path, cfg.imu)
    imu = validate_imu(imu, cfg.imu.max_gap_s)
    partial = [o for o in outages or [] if o.satellites > 0]
    rg = ranges = None
    if cfg.gnss.format in RAW_FORMATS:
        rg = read_raw_gnss(gnss_path, cfg.gnss.format, cfg.gnss.nav)
        raw = as_fixes(rg.sol, rg.path)
    elif partial:
        raise InputError(
            f"--outage {partial[0].start_s:g}:{partial[0].length_s:g}:{partial[0].satellites}: "
            "keeping K satellites needs raw measurements (--gnss-format ubx-raw or rinex-obs)"
        )
    else:
        raw = read_fixes(gnss_path, cfg.gnss.format, date_hint_gpst=float(imu.t[0]))
    imu_all = imu
    fixes_all, fixes, imu = usable_fixes(cfg, imu_all, raw, span, imu_path, gnss_path)
    t_first = float(fixes.t[0])  # the outage windows' origin: the first fix of all satellites
    if rg is not None:
        # the outages act on the measurements: inside each window only its K highest
        # satellites (none for K = 0), so both the single-point fixes and the tight
        # filter's ranges there are what those satellites give (and no reference position
        # from inside a window reaches the ranges)
        windows = [(*o.window(t_first), o.satellites) for o in outages or []]
        kept = keep_highest(rg.obs, rg.sol.el_rad, rg.obs.t_epoch, windows)
        sol = rg.sol
        if windows:
            sol = single_point(rg.obs, rg.eph, states=rg.states, rows_kept=kept)
            fixes_all, fixes, imu = usable_fixes(
                cfg, imu_all, as_fixes(sol, rg.path), span, imu_path, gnss_path
            )
        ranges = range_measurements(rg.obs, rg.eph, sol, rg.states, rows_kept=kept)
    return log_from_records(cfg, imu, fixes, fixes_all, time_info, outages, ranges, t_first)


def usable_fixes(cfg: PfnavConfig, imu, raw, span, imu_path, gnss_path) -> tuple:
    """The fixes read, validated, of the quality asked for, inside the cut (with the IMU
    samples the cut keeps): ``(all fixes, fixes kept, IMU samples)``; too few is one line."""
    fixes_all = validate_fixes(raw, cfg.gnss.max_speed_mps)
    check_overlap(imu, fixes_all)
    keep_q = (fixes_all.quality >= 1) & (fixes_all.quality <= cfg.gnss.max_quality)
    fixes = fixes_all.select(keep_q)
    if (~keep_q).any():
        fixes.skipped[f"quality_worse_than_{cfg.gnss.max_quality}"] = int((~keep_q).sum())
    imu, fixes = cut_to_span(imu, fixes, span)
    if len(imu) < 2:
        raise InputError(f"{imu_path}: fewer than two IMU samples inside --from/--to")
    if len(fixes) < 2:
        if len(fixes_all) < 2:
            raise InputError(f"{gnss_path}: fewer than two usable fixes ({len(fixes_all)})")
        raise InputError(
            f"{gnss_path}: fewer than two fixes to use: {len(fixes)} of {len(fixes_all)} have "
            f"quality 1..{cfg.gnss.max_quality} ([gnss] max_quality) inside --from/--to"
        )
    return fixes_all, fixes, imu


def log_from_records(cfg, imu, fixes, fixes_all, time_info, outages, ranges, t_first) -> Log:
    """The log from its usable fixes: their velocity, the outage mask (windows from
    ``t_first``), the platform and the IMU's clock."""
    # the fixes' velocity (reported, or of the smoothed track) for the clock and the mount
    track = along_track(fixes, cfg.gnss)
    vel_ned = track.vel_enu[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
    t0 = float(imu.t[0])
    use = apply_outages(fixes.t - t0, outages or [], float(imu.t[-1] - t0), t_first - t0)
    vel_lag, time_info["gnss_velocity_lag"] = fixes_velocity_lag(fixes, use, cfg.gnss)
    platform, platform_how = resolve_platform(cfg.strapdown.platform, vel_ned[use])
    # the gyro lines up with the course the velocities turn, at the time they describe
    lag_sd = float(time_info["gnss_velocity_lag"].get("sigma_s", 0.0) or 0.0)
    time_info["residual_offset"] = align_imu_clock(
        imu, fixes.t[use] - vel_lag, vel_ned[use], cfg.imu.estimate_time_offset, platform,
        cfg.strapdown.lever_arm_frd_m, lag_sd,
    )  # fmt: skip
    counts = {"imu": _record_counts(imu), "gnss": _record_counts(fixes)}
    counts["gnss"]["read"] = fixes_all.rows_read
    log = Log(
        counts, imu, fixes, track, vel_ned, use, platform, platform_how, time_info,
        float(imu.t[0]),  # the run's origin: the first IMU sample on the aligned clock
        vel_lag,
    )  # fmt: skip
    if ranges is not None:
        # on the run clock, as the fixes: from the first IMU sample once its clock is aligned
        ranges.t = ranges.t_gpst - log.t0
    log.ranges = ranges
    log.t_first_fix = t_first
    return log


def fixes_velocity_lag(fixes, use: np.ndarray, c) -> tuple[float, dict]:
    """How late [s] the fixes' reported velocities are against their positions
    (:func:`pfnav.nav.alignment.velocity_lag`, from the fixes outside the windows), or the
    ``[gnss] velocity_lag_s`` given; 0 for fixes without velocities (a track's slope has
    no lag). Returns the lag and what was found."""
    if c.velocity_lag_s is not None:
        return float(c.velocity_lag_s), {"estimated": False, "given_s": c.velocity_lag_s}
    if fixes.vel_enu_mps is None:
        return 0.0, {"estimated": False, "why": "the fixes carry no velocities"}
    import pymap3d

    enu = np.stack(
        pymap3d.geodetic2enu(
            fixes.lat_deg, fixes.lon_deg, fixes.h_m,
            fixes.lat_deg[0], fixes.lon_deg[0], fixes.h_m[0],
        ),
        axis=1,
    )  # fmt: skip
    return velocity_lag(fixes.t, enu, fixes.vel_enu_mps, use, std_m=fixes.std_enu_m)
