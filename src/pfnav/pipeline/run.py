"""The run every model takes: read → start → filter → solution → score → write.

:func:`run` is ``pfnav run`` and ``pfnav demo``: the request's files in, the solution's
files out. Each model plugs its own start (its front end) into the same stages; on arrays,
:func:`fuse` is the along-track run without the files."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import Outage
from pfnav.filters.particle import FilterDegeneracyError
from pfnav.io.outdir import OutputDir, plan_output
from pfnav.io.tables import InputError
from pfnav.pipeline.clock import filter_clock
from pfnav.pipeline.filtering import filter_along_track, filter_ins
from pfnav.pipeline.read import asked_method, check_inputs, planned_model, read_run
from pfnav.pipeline.resources import check_run_resources
from pfnav.pipeline.score import score_along_track
from pfnav.pipeline.solution import solution_along_track, strapdown_solution
from pfnav.pipeline.start_along_track import (
    along_track_method,
    degraded_inputs,
    log_model_settings,
    reduce_log,
    sensor_log,
)
from pfnav.pipeline.start_strapdown import (
    degrade_fixes,
    degraded_config,
    sensor_frames,
    start_ins,
    strapdown_method,
)
from pfnav.pipeline.types import FusionRun, Log, RunRequest, Solution
from pfnav.pipeline.write import run_outputs, write_solution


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
    smooth: bool = False,
    gnss_jump: np.ndarray | None = None,
    on_track: bool = False,
    truth_on_track: bool | None = None,
) -> FusionRun:
    """The along-track filter on arrays, scored against ``truth`` when given (and with
    ``smooth``, its smoother too: ``FusionRun.smoothed``, ``summary["smoothed"]``).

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
    gnss_jump : ndarray or None
        Per fix, the variance (m²) a gap before it leaves in the fed distance
        (``AlongTrackLog.gnss_jump``; taken only where the GNSS error is the random walk of
        a distance integrated from speeds, whose state the distance on the track holds).
    on_track : bool
        The fixes are a sensor log's track: score the run as ``pfnav run`` scores one, on the
        distance along that track (d with the GNSS-error state's share,
        ``FusionRun.on_track``).
    truth_on_track : bool or None
        The truth carries the fixes' integration error (``AlongTrackLog.truth_on_track``):
        score on the track; else on it with the σ of the fixes' integration random walk
        added (``FusionRun.position``). None: as ``on_track``.
    """
    if cfg.model.gnss_rw_density <= 0.0:
        # a Gauss–Markov error decays and the track does not hold it: a frame's jump there
        # would be forgotten in τ (d itself would need it); the fixes' mean bridge stands
        gnss_jump = None
    run = filter_along_track(
        cfg, imu_t, acc_x, gnss_t, gnss_d, gnss_std, outages, counts, smooth=smooth,
        gnss_jump=gnss_jump,
    )  # fmt: skip
    run.on_track = on_track
    run.truth_on_track = on_track and truth_on_track is not False
    run.track_rw_density = cfg.model.gnss_rw_density
    score_along_track(run, truth)
    return run


def fuse_simulated(
    cfg: PfnavConfig, seed: int, outages: list[Outage], smooth: bool = False
) -> FusionRun:
    """Simulate the drive of ``cfg.simulation`` with ``seed`` and fuse it, scored against its
    truth (the filter keeps its own seed, ``cfg.filter.seed``)."""
    from pfnav.sim.drive1d import simulate

    sim = simulate(cfg.simulation, seed)
    return fuse(
        cfg, sim.imu_t, sim.acc_x, sim.gnss_t, sim.gnss_d, outages=outages, truth=sim.truth,
        smooth=smooth,
    )  # fmt: skip


def run_along_track(cfg: PfnavConfig, log: Log, req: RunRequest) -> Solution:
    """The along-track model's start, filter, score and solution over a read log."""
    if req.coupling != "loose":
        raise InputError(
            "--coupling tight is the 3-D model's (the along-track model takes fixes only)"
        )
    if req.truth_offset is not None:
        raise InputError(
            "--truth-offset is the 3-D model's (it moves a truth on the map; the along-track "
            "model scores distances along the fixes' own track)"
        )
    method, method_why = along_track_method(cfg, req.method, log.along is None)
    cfg = cfg.model_copy(update={"filter": cfg.filter.model_copy(update={"method": method})})
    alog = reduce_log(cfg, log)  # start
    _, model_info = log_model_settings(cfg, alog)
    cfg, d_in, d_std = degraded_inputs(cfg, alog, req.degrade)
    run = filter_along_track(
        cfg, alog.imu_t, alog.f_fwd, alog.gnss_t, d_in, d_std, req.outages, alog.counts,
        smooth=req.smooth,
        gnss_jump=alog.gnss_jump if cfg.model.gnss_rw_density > 0.0 else None,
    )  # fmt: skip
    run.on_track = alog.track is not None
    run.truth_on_track = run.on_track and alog.truth_on_track
    run.track_rw_density = cfg.model.gnss_rw_density
    err = score_along_track(run, alog.truth)
    s = run.summary
    s["inputs"] = req.paths()
    s["filter_reason"] = method_why
    if alog.track is not None:
        s["inputs"]["time_origin_gpst_s"] = alog.t0
        s["imu_time_base"] = alog.time_info
        s["model_settings"] = model_info
        if alog.acc_error is not None:
            s["reduction_error"] = alog.acc_error.summary()
        s["mount_rpy_deg"] = list(alog.force.mount_rpy_deg)
        s["mount_estimated"] = alog.force.estimated
        # the along-track model takes the antenna's arm for the IMU's clock only
        s["lever_arm"] = cfg.strapdown.lever_arm()
        s["gnss_degrade"] = None if req.degrade is None else req.degrade.summary()
    return solution_along_track(run, alog, err)


def run_strapdown(cfg: PfnavConfig, log: Log, req: RunRequest) -> Solution:
    """The strapdown model's start, filter, score and solution over a read log."""
    method, method_why = strapdown_method(cfg, req)
    req = replace(req, method=method)  # the summary's, whichever chose it
    t, w, f, fixes, info = sensor_frames(cfg, log)  # start: the platform frame
    fed = fixes
    ranges = None
    if req.coupling == "tight":
        if log.ranges is None:
            raise InputError(
                "--coupling tight takes each satellite's measurements: give raw ones "
                "(--gnss-format ubx-raw or rinex-obs)"
            )
        if req.degrade is not None:
            raise InputError("--gnss-degrade degrades fixes; --coupling tight takes none")
        if req.smooth and method == "rbpf":
            # its smoother replays each line as one navigator, which takes the EKF's gate
            # where the bank drew multipath indicators (not recorded): refused, not wrong
            raise InputError(
                "--smooth with a tightly coupled bank (--filter rbpf) is not implemented yet: "
                "smooth the tight EKF (--filter ekf)"
            )
        ranges = log.ranges
    if req.degrade is not None:
        fed = degrade_fixes(fixes, req.degrade)
        cfg = degraded_config(cfg, req.degrade)
    # the windows' origin, on the run clock: the read stage's (a raw log's fixes inside a
    # window at its start are gone by now)
    t_first = float(fixes.t[0]) if log.t_first_fix is None else log.t_first_fix - log.t0
    with filter_clock() as clock:  # the compilation of the kernels said apart
        start = start_ins(cfg, t, w, f, fed, method, req.outages, ranges=ranges,
                          t_first_fix=t_first)  # fmt: skip
        ins = filter_ins(start, smooth=req.smooth)
    sol = strapdown_solution(cfg, log, req, start, ins, info, fixes, fed, clock["runtime_s"],
                             compile_s=clock["compile_s"])  # fmt: skip
    sol.summary["filter_reason"] = method_why
    return sol


MODEL_RUNS: dict[str, Callable[[PfnavConfig, Log, RunRequest], Solution]] = {
    "along-track": run_along_track,
    "strapdown": run_strapdown,
}
ALONG_TRACK_FILTERS = ("pf", "ukf")  # filters only the along-track model has


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def choose_model(req: RunRequest, log: Log, cfg: PfnavConfig | None = None) -> tuple[str, str]:
    """The model a run takes and why, in words for the summary. ``--model`` decides when it
    is given; otherwise a 6-axis IMU log with fixes runs the 3-D strapdown model, and a
    one-axis log (pfnav's along-track CSV, t and acc_x) the paper's along-track model — as
    does ``--filter pf`` or ``ukf``, which only the along-track model has.

    Raises
    ------
    InputError
        Options only the along-track model takes, on a log that runs the 3-D model."""
    if req.model != "auto":
        return req.model, f"--model {req.model}"
    if log.along is not None:
        return "along-track", "a one-axis IMU log (t, acc_x): the paper's along-track model"
    method, where = asked_method(cfg, req) if cfg is not None else (req.method, "--filter")
    if method in ALONG_TRACK_FILTERS:
        return "along-track", f"{where} runs the along-track model only"
    if req.along_track_options:
        raise InputError(
            f"{req.along_track_options[0]} sets the along-track model; this 6-axis IMU log "
            "runs the 3-D model unless --model along-track is given"
        )
    return "strapdown", (
        "a 6-axis IMU log with fixes: the 3-D strapdown model (--model along-track for the "
        "paper's 1-D model)"
    )


FILTERS = ("pf", "rbpf", "ekf", "ukf")


def check_filter_options(cfg: PfnavConfig, req: RunRequest, model: str) -> None:
    """Options given on the command line that the run's filter does not use are an error,
    not ignored: ``--particles`` with a Kalman filter (EKF, UKF: no particles), ``--seed``
    with one unless ``--gnss-degrade`` is given (the seed also draws its noise; a Kalman
    filter draws no random numbers), ``--proposal`` with any filter but the along-track PF.

    Raises
    ------
    InputError"""
    if model == "along-track":
        method = along_track_method(cfg, req.method, sensor_log(cfg, req.imu))[0]
    else:
        method = strapdown_method(cfg, req)[0]
    given = set(req.filter_options)
    what = f"the {model} {method.upper()}"
    if method in ("ekf", "ukf"):
        if "--particles" in given:
            raise InputError(
                f"--particles sets the particle filters' N; {what} has no particles "
                f"(--filter {'pf or rbpf' if model == 'along-track' else 'rbpf'})"
            )
        if "--seed" in given and req.degrade is None:
            raise InputError(
                f"--seed seeds the particle filters and --gnss-degrade's noise; {what} draws "
                "no random numbers and no --gnss-degrade is given"
            )
    if "--proposal" in given and not (model == "along-track" and method == "pf"):
        raise InputError(
            f"--proposal sets the along-track PF's proposal; {what} has none (--filter pf)"
        )


def run(
    cfg: PfnavConfig,
    req: RunRequest,
    out_dir: str | Path | OutputDir,
    draw: Callable[[Path, Path], object] | None = None,
    report: bool = False,
) -> Solution:
    """One run: read the request's files, start the model, filter, score against the truth,
    and write the solution into ``out_dir``; ``draw`` (e.g.
    :func:`pfnav.report.figures.draw_run`) draws its figures into ``out_dir/figures``,
    and ``report`` writes ``report.html``. The folder is checked before any work
    (:func:`pfnav.io.outdir.plan_output`): a file there that pfnav did not write, or changed
    since, is never replaced, and an input never written over; what an earlier run left there
    and this one does not write is removed. An :class:`~pfnav.io.outdir.OutputDir` the caller
    planned (``pfnav demo``'s) is written through as it is."""
    if req.model != "auto" and req.model not in MODEL_RUNS:
        raise InputError(f"--model {req.model!r}: auto, along-track or strapdown")
    if req.method is not None and req.method not in FILTERS:
        raise InputError(f"--filter {req.method!r}: pf, rbpf, ekf or ukf")
    # the files first, then the options and what they ask of the machine, then the output
    # folder — all before any work is done
    check_inputs(req)
    planned = planned_model(cfg, req)
    if planned is not None:
        check_filter_options(cfg, req, planned)
    check_run_resources(cfg, req)  # the particles' and the smoother's memory, from the files
    inputs = (req.imu, req.gnss, req.truth)
    out = out_dir
    if not isinstance(out, OutputDir):
        files = run_outputs(req.smooth, draw is not None, report)
        out = plan_output(out_dir, "run", files, inputs, family=run_outputs())
    try:
        if req.live_start is not None:
            # the start from the first seconds, the rest causal: a live stream's solution
            from pfnav.pipeline.causal import run_files

            if planned != "strapdown":
                raise InputError("--live-start runs the 3-D model (a 6-axis log)")
            model, why = "strapdown", "--live-start: the 3-D model, causal"
            req = replace(req, model=model)
            sol = run_files(cfg, req)
        else:
            log = read_run(cfg, req)
            model, why = choose_model(req, log, cfg)
            if planned is None:
                check_filter_options(cfg, req, model)
            req = replace(req, model=model)
            sol = MODEL_RUNS[model](cfg, log, req)
    except FilterDegeneracyError as e:
        # what the filter could not follow came from the inputs: name them
        raise FilterDegeneracyError(f"{req.gnss} with {req.imu}: {e}") from None
    sol.summary["model"], sol.summary["model_reason"] = model, why
    if req.truth is not None:
        # the fixes scored against themselves (an RTK log's truth): "GNSS alone" is no
        # comparison then, and the report says so (degraded fixes are one again)
        sol.summary["truth_is_fixes"] = req.degrade is None and _same_file(req.truth, req.gnss)
    write_solution(sol, out)
    if draw is not None:
        with out.staging("figures") as tmp:
            draw(out.root, tmp)  # from the files just written, as the report is
    # before the report, which shows the figures it finds: none of an earlier run's
    out.remove_stale()
    if report:
        from pfnav.report.html import write_report

        write_report(out)
    return sol
