"""The filter stage: a model and a filter over a log's samples, for both models. The filter
is built from the configuration; the equations are the model's (:mod:`pfnav.models`) and
the loops the compiled kernels' (:mod:`pfnav.filters`)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pfnav import progress
from pfnav.config import PfnavConfig
from pfnav.evaluate.outages import FIX_USED, Outage, apply_outages, fix_status
from pfnav.filters.ins import (
    COUNT_DOWNWEIGHTED,
    COUNT_FLOORED,
    COUNT_NONFINITE,
    COUNT_SAT_DOWNWEIGHTED,
    OPT_COV_EVERY,
    OPT_NHC_EVERY,
    OPT_ZUPT_EVERY,
    ins_bank_run,
    kernel_carry,
    line_records,
    raw_records,
    run_intervals,
    smoother_records,
)
from pfnav.filters.kalman import KalmanFilter, gross_nis_limit
from pfnav.filters.particle import (
    FilterDegeneracyError,
    ParticleFilter,
    ParticleFilterSettings,
    run_filter,
    warm_up,
)
from pfnav.filters.particle_smoother import heaviest_lines
from pfnav.filters.rbpf import RaoBlackwellisedParticleFilter
from pfnav.filters.sequential import FilterResult, SequentialFilter, initial_guess
from pfnav.io.tables import InputError
from pfnav.models.along_track import (
    GS_DOWNWEIGHTED,
    GS_REJECTED,
    GS_RELEASES,
    GS_VB_ALPHA,
    GS_VB_BETA,
    GS_VB_MAX,
    GS_VB_MIN,
    N_STATES,
    AlongTrackModel,
)
from pfnav.models.strapdown import (
    N_AD,
    N_AUX,
    N_KINDS,
    TH_GNSS_GM_SIGMA,
    TH_LEVER,
    core_states,
    gnss_error_index,
)
from pfnav.pipeline.clock import filter_clock
from pfnav.pipeline.consistency import consistency_summary
from pfnav.pipeline.resources import check_along_track, check_strapdown
from pfnav.pipeline.start_strapdown import InsStart, start_ins
from pfnav.pipeline.types import Fixes3D, FusionRun, InsSolution

# the along-track filters with a smoother
SMOOTHED_METHODS = ("pf", "rbpf", "ekf", "ukf")


def build_filter(
    cfg: PfnavConfig,
    model: AlongTrackModel | None = None,
    d0: float | None = None,
    v0: float | None = None,
    particles: int | None = None,
    smooth: bool = False,
) -> SequentialFilter:
    """The along-track filter ``cfg.filter.method`` names, on the model of ``cfg.model``;
    ``smooth``: one that keeps what its smoother needs."""
    model = model or AlongTrackModel.from_config(cfg.model)
    settings = ParticleFilterSettings.from_config(cfg.filter)
    if particles is not None:
        settings = replace(settings, particles=particles)
    method = cfg.filter.method
    if method == "pf":
        return ParticleFilter(model, settings, d0, v0, smooth=smooth)
    # a gross fix is one whose NIS alone would trip the PF's divergence monitor, in the filters
    # [filter] gross_fixes names: by default the PF alone. The others' own sigma does not cover
    # a real log's misfits yet (drive0708, RTK fixes, five windows: the EKF's 95 % coverage is
    # 0.89, and with the rule it rejected 195 fixes and re-seeded 96 times, RMSE 6.21 -> 8.55 m,
    # the RBPF's 5.50 -> 7.72 m); without it a 10 km fix pulls them (tests/test_gross_fixes.py)
    rule = method in cfg.filter.gross_fixes
    if method == "rbpf":
        filt = RaoBlackwellisedParticleFilter(model, settings, d0, v0, smooth=smooth)
        if not rule:
            filt.gross_limit = math.inf
        return filt
    gross = gross_nis_limit(cfg.filter.monitor_fixes, cfg.filter.monitor_false_alarm)
    gross = gross if rule else math.inf
    return KalmanFilter(
        model, method, cfg.filter.gnss_gate, d0, v0, cfg.filter.gnss_gate_release, smooth, gross
    )


def sample_counts(counts: dict | None, keep, gnss_t, imu_t) -> dict:
    """The ``samples`` section of either model's summary: the read stage's counts (read,
    used, skipped by reason) with what the filter did not take — the fixes the outages
    removed and those outside the IMU's time span. Times on one clock [s]."""
    samples = {k: dict(v) for k, v in (counts or {}).items()}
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
    samples["gnss"]["used"] = int((fix_status(keep, gnss_t, imu_t) == FIX_USED).sum())
    return samples


def filter_along_track(
    cfg: PfnavConfig,
    imu_t: np.ndarray,
    acc_x: np.ndarray,
    gnss_t: np.ndarray,
    gnss_d: np.ndarray,
    gnss_std: np.ndarray | None = None,
    outages: list[Outage] | None = None,
    counts: dict | None = None,
    smooth: bool = False,
    gnss_jump: np.ndarray | None = None,
) -> FusionRun:
    """The along-track filter over a log's arrays: IMU times [s, strictly increasing] and
    forward specific force [m/s²]; fix times [s], along-track positions [m] and optional σ
    [m] and gap variances [m²] (``gnss_jump``: what a gap before a fix leaves in doubt,
    :func:`pfnav.pipeline.start_along_track.reduce_log`), less those inside ``outages``.
    The summary holds the run's settings, counts and start;
    :func:`pfnav.pipeline.score.score_along_track` adds the truth's scores. ``smooth``: the
    smoothed solution too (``FusionRun.smoothed``; the Kalman filters' RTS)."""
    outages = outages or []
    if smooth and cfg.filter.method not in SMOOTHED_METHODS:
        raise InputError(
            f"--smooth: the along-track {cfg.filter.method} has no smoother yet; these have "
            f"({', '.join(SMOOTHED_METHODS)})"
        )
    if imu_t.size < 2:
        raise InputError("the IMU data has fewer than two usable samples")
    if gnss_t.size == 0:
        raise InputError("the GNSS data has no usable fixes")
    # the particles' and the smoother's memory, and the particles' time, on the log's size
    check_along_track(
        cfg.filter.method, cfg.filter.particles, len(cfg.filter.snapshots_s), imu_t.size,
        gnss_t.size, smooth, cfg.filter.max_runtime_h,
    )  # fmt: skip
    keep = apply_outages(gnss_t, outages, float(imu_t[-1]))
    model = AlongTrackModel.from_config(cfg.model)
    var = None if gnss_std is None else gnss_std[keep] ** 2
    d0, v0 = initial_guess(gnss_t[keep], gnss_d[keep])
    with filter_clock() as compiling:  # a tiny run first: the kernels compiled, said apart
        warm_up(lambda: build_filter(cfg, model, d0, v0, particles=4))
    label = f"along-track {cfg.filter.method.upper()}"
    if cfg.filter.method in ("pf", "rbpf"):
        label += f", {cfg.filter.particles} particles"
    jump = None if gnss_jump is None else np.asarray(gnss_jump, float)[keep]
    # the warm-up's signatures are not always the run's: what the run compiles is said too
    with filter_clock() as clock:
        filt = build_filter(cfg, model, d0, v0, smooth=smooth)
        res = run_filter(
            filt, imu_t, acc_x, gnss_t[keep], gnss_d[keep], var, tuple(cfg.filter.snapshots_s),
            label, gnss_jump=jump,
        )  # fmt: skip
    wall = clock["runtime_s"]
    smoothed, wall_s, compile_smoother = None, 0.0, 0.0
    if smooth:
        with filter_clock() as sclock:
            # with the distance along the track where the smoother gives it
            mean, std = getattr(filt, "smoothed_outputs", filt.smoothed)()
        wall_s, compile_smoother = sclock["runtime_s"], sclock["compile_s"]
        k = res.t.size
        one = (res.t, mean, std, np.ones(k), np.zeros(k, dtype=bool))
        # the smoothers that give the distance along the track give it as a last column
        smoothed = (
            FilterResult.from_outputs(*one) if mean.shape[1] > N_STATES else FilterResult(*one)
        )
    duration = float(imu_t[-1] - imu_t[0])
    summary: dict = {
        "settings": cfg.model_dump(exclude={"simulation"}),
        "samples": sample_counts(counts, keep, gnss_t, imu_t),
        "duration_s": duration,
        "runtime_s": wall,  # filtering only: the kernels' compilation apart
        "compile_s": compiling["compile_s"] + clock["compile_s"] + compile_smoother,
        "real_time_factor": duration / wall if wall > 0 else float("inf"),
        "filter": cfg.filter.method,
        "resampling_steps": int(res.resampled.sum()),
        "min_ess": float(np.min(res.ess)),
        "gnss_gated": int(res.gated),
        "ukf_negative_pivots": int(res.negative_pivots),
        "gnss_outlier_releases": int(filt.gnss_state[GS_RELEASES]),
        # fixes rejected against the filter's prediction: gated (EKF/UKF), gross or read as
        # outliers (PF); none of them moved the estimate
        "gnss_rejected": int(res.gated + filt.gnss_state[GS_REJECTED]),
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
    fix_nis = fix_factor = None
    if getattr(filt, "fix_nis", None):
        # the consistency monitor of the one aiding kind, the along-track fixes (fixes read
        # as gross moved nothing: counted as rejected; those beyond the NIS limit used with
        # their variance inflated: down-weighted)
        t_nis = np.concatenate([b[0] for b in filt.fix_nis])
        nis = np.concatenate([b[1] for b in filt.fix_nis])
        lam = np.concatenate([b[2] for b in filt.fix_nis])
        factor = np.sqrt(np.where(np.isfinite(lam), lam, 1.0))
        # per offered fix: the filter saw the kept ones inside the IMU's span, matched by time
        fix_nis, fix_factor = np.full(gnss_t.size, np.nan), np.full(gnss_t.size, np.nan)
        kept = np.flatnonzero(keep)
        pos = np.minimum(np.searchsorted(gnss_t[kept], t_nis), kept.size - 1)
        hit = gnss_t[kept][pos] == t_nis
        fix_nis[kept[pos[hit]]] = nis[hit]
        fix_factor[kept[pos[hit]]] = np.where(np.isfinite(nis), factor, np.nan)[hit]
        entry = consistency_summary(
            t_nis, nis, sigma_factor=factor, downweighted=int(filt.gnss_state[GS_DOWNWEIGHTED])
        )
        entry["rejected"] = int(filt.gnss_state[GS_REJECTED])
        entry["adaptive"] = bool(model.gnss_sigma_adapt)
        # the along-track distance's one row per fix (the 3-D kinds are gnss_pos_h/_v)
        summary["consistency"] = {"gnss_position": entry}
        summary["gnss_downweighted"] = entry["downweighted"]
        if model.gnss_sigma_adapt:
            # the scale's own range (the per-fix factors above include the down-weighted
            # fixes' inflation)
            gs = filt.gnss_state
            if gs[GS_VB_ALPHA] > 0:
                entry["sigma_factor_final"] = math.sqrt(gs[GS_VB_BETA] / gs[GS_VB_ALPHA])
                entry["sigma_factor_min"] = math.sqrt(gs[GS_VB_MIN])
                entry["sigma_factor_max"] = math.sqrt(gs[GS_VB_MAX])
            # the fixes' σ as their innovations calibrate it (σ factor: median over the run,
            # final), the 3-D model's key ("position": the along-track row; 3-D "position_h")
            used = factor[np.isfinite(nis)]
            summary["gnss_sigma_factor"] = {
                "position": {
                    "median": float(np.median(used)) if used.size else 1.0,
                    "final": entry["sigma_factor_final"],
                }
            }
    if smooth:
        summary["smoother_runtime_s"] = wall_s
    # the windows on the run clock [s], scored or not (a run without truth has them too)
    summary["outage_windows_s"] = [list(o.window(float(gnss_t[0]))) for o in outages]
    return FusionRun(
        res, gnss_t, gnss_d, keep, outages, summary, smoothed=smoothed, fix_nis=fix_nis,
        fix_sigma_factor=fix_factor,
    )  # fmt: skip


def _propagations(s: InsStart) -> int:
    """How many covariance propagations the 3-D kernel makes over the log (its
    ``update_due`` samples), so the smoother's records are allocated once, to size."""
    k = np.arange(s.k0 + 1, s.t.size)
    o = s.opts
    due = ((k - s.k0) % max(1, int(o[OPT_COV_EVERY])) == 0) | (k == s.t.size - 1)
    due |= (k % int(o[OPT_ZUPT_EVERY]) == 0) | (k % int(o[OPT_NHC_EVERY]) == 0)
    fx_t = s.fixes.t[s.fixes.t > s.t[s.k0]]
    if s.ranges is not None:
        fx_t = np.concatenate([fx_t, s.ranges.t[s.ranges.t > s.t[s.k0]]])
    at = np.searchsorted(s.t, fx_t, side="left") - (s.k0 + 1)
    due[at[(at >= 0) & (at < k.size)]] = True
    return int(due.sum())


def _kernel(s: InsStart, rec: tuple, lines: tuple, label: str = "3-D filter") -> tuple:
    """One call of the 3-D kernel from a start (its state arrays are advanced in place), with
    a progress bar over its samples where one is showing (:mod:`pfnav.progress`)."""
    counter = np.zeros(1, np.int64)
    return progress.watch(
        lambda: _kernel_call(s, rec, lines, counter), counter, s.t.size - 1 - s.k0, label
    )


def _kernel_call(s: InsStart, rec: tuple, lines: tuple, counter: np.ndarray) -> tuple:
    raw = raw_records(s.ranges)
    dt_imu, dt_raw = run_intervals(s.t, s.k0, raw)
    carry = kernel_carry(s.q.shape[0], s.k0, dt_imu, s.theta, raw, dt_raw)
    extras = navigator_extras(s)
    return kernel_block(s, rec, lines, raw, counter, carry, extras, s.t.size, s.t.size - 1)


def navigator_extras(s: InsStart) -> tuple:
    """The navigators' state beside the start's own arrays, as it starts: the accelerometer
    biases, the scale factors (accelerometer, gyro), the model's extras (the receiver clock
    of a tight start) and the aiding kinds' noise scales (:func:`kernel_block`)."""
    n_p = s.q.shape[0]
    return (
        np.zeros((n_p, 3)),
        np.zeros((n_p, 3)),
        np.zeros((n_p, 3)),
        np.zeros((n_p, N_AUX)) if s.aux0 is None else s.aux0.copy(),
        np.zeros((n_p, N_KINDS, N_AD)),
    )


def kernel_block(
    s: InsStart,
    rec: tuple,
    lines: tuple,
    raw: tuple,
    counter: np.ndarray,
    carry: tuple,
    extras: tuple,
    k_to: int,
    k_last: int,
) -> tuple:
    """The 3-D kernel over the start's arrays from the carry's next sample up to ``k_to``
    (exclusive; :func:`pfnav.filters.ins.ins_bank_run`): the navigators' state (the start's
    arrays and ``extras``, :func:`navigator_extras`) and the ``carry``
    (:func:`pfnav.filters.ins.kernel_carry`) advance in place, so the next call goes on
    where this one stopped. ``k_last``: the log's last sample (-1: a stream's, not known)."""
    fx = s.fixes
    ba, sa, sg, aux, adapt = extras
    return ins_bank_run(
        np.ascontiguousarray(s.t, float),
        np.ascontiguousarray(s.w_frd, float),
        np.ascontiguousarray(s.f_frd, float),
        np.ascontiguousarray(s.static, np.bool_),
        np.ascontiguousarray(fx.t, float),
        np.ascontiguousarray(fx.llh, float),
        np.ascontiguousarray(fx.vel_ned, float),
        np.ascontiguousarray(s.fix_std_ned, float),
        np.ascontiguousarray(fx.vel_std_ned, float),
        # tightly coupled: no fix is an update (they started the filter)
        np.ascontiguousarray(s.keep if s.ranges is None else np.zeros_like(s.keep), np.bool_),
        s.q,
        s.vel_ned,
        s.llh,
        ba,
        s.bias_gyro,
        sa,
        sg,
        aux,
        adapt,
        s.p0,
        s.log_w,
        s.theta,
        s.opts,
        s.k0,
        s.rng,
        *rec,
        lines,
        raw,
        counter,
        carry,
        k_to,
        k_last,
    )


def filter_ins(
    s: InsStart,
    smooth: bool = False,
    jitters: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> InsSolution:
    """The 3-D kernel from its start; a navigator whose state turns non-finite stops the run
    with the time (:class:`pfnav.filters.particle.FilterDegeneracyError`). ``smooth``:
    ``InsSolution.smoothed``, the smoothed solution at the same times — the EKF's RTS, the
    EKF bank's (``rbpf``) the RTS along its heaviest ancestral lines
    (:func:`_smoothed_rbpf`). ``jitters`` (IMU samples, heading jitters [rad], the variances
    they added [rad²]): a one-navigator replay of such a line."""
    n_p = s.q.shape[0]
    n = s.p0.shape[1]
    if smooth and jitters is None:  # the smoother's records, on the log's own size
        check_strapdown("rbpf" if n_p > 1 else "ekf", n_p, n, s.t.size, s.fixes.t.size, True)
    start = _copy_start(s) if smooth and n_p > 1 else None
    cap = _propagations(s) + 1 if smooth and n_p == 1 else 0
    rec = smoother_records(cap, n)
    jk, jd, jv = jitters if jitters is not None else (None, None, None)
    # the bank resamples at most once an epoch: a fix's, or a raw epoch's (tight coupling)
    n_epochs = s.fixes.t.size + (s.ranges.t.size if s.ranges is not None else 0)
    lines = line_records(n_epochs if start is not None else 0, n_p, jk, jd, jv)
    label = "3-D EKF" if n_p == 1 else f"3-D EKF bank (rbpf), {n_p} navigators"
    sol = ins_solution(s, _kernel(s, rec, lines, label))
    if smooth and n_p == 1:
        m = int(rec[5][0])
        # the kernel advanced the start's covariance in place: it ends as the last P
        sol.smoothed = _smoothed_ins(sol, sol.out_idx, [r[:m] for r in rec[:5]], s.p0[0])
    elif smooth:
        sol.smoothed = _smoothed_rbpf(sol, start, s.log_w, lines)
    return sol


def ins_solution(s: InsStart, res: tuple) -> InsSolution:
    """The 3-D solution from the kernel's outputs over a start (one call's, or the blocks'
    joined: :mod:`pfnav.pipeline.causal`); a navigator that turned non-finite stops the run
    with the time (:class:`pfnav.filters.particle.FilterDegeneracyError`)."""
    n = s.p0.shape[1]
    n_p = s.q.shape[0]
    idx, llh, vel, rpy, ba, bg, sd_out, ess, counts, tau, cov_ne, sig_f, nis, mp, weight = res
    if counts[COUNT_NONFINITE] >= 0:
        k_bad = int(counts[COUNT_NONFINITE])
        raise FilterDegeneracyError(
            f"the navigator's state turned non-finite at t = {s.t[k_bad]:.3f} s (IMU sample "
            f"{k_bad}): the IMU's samples there or the filter's settings cannot be navigated"
        )
    kernel_counts = {
        "gnss_used": int(counts[0]),
        "gnss_rejected": int(counts[1]),
        "gnss_downweighted": int(counts[COUNT_DOWNWEIGHTED]),
        "resamplings": int(counts[2]),
        "gate_releases": int(counts[3]),
        "covariance_floors": int(counts[COUNT_FLOORED]),
        "satellites_downweighted": int(counts[COUNT_SAT_DOWNWEIGHTED]),
        "static_samples": int(s.static.sum()),
    }
    info = {**s.info, "time_offset_s": float(tau[-1]) if s.time_offset_state else None}
    info["gnss_sigma_split"] = _sigma_split(s)
    info["states"] = int(n)  # the error state's size (the clock's and the offset's included)
    if s.ranges is not None:
        # each satellite's pseudorange weight, as a share of its full weight (the
        # navigators' mean; pfnav.filters.ins._raw_epoch)
        info["range_weights"] = range_weight_summary(s.t[idx], weight, s.ranges.satellites)
    if s.ranges is not None and n_p > 1:
        info["multipath"] = multipath_summary(s.t[idx], mp, s.ranges.satellites)
    offset = tau if s.time_offset_state else None
    sol = InsSolution(
        s.t[idx],
        llh,
        vel,
        rpy,
        ba,
        bg,
        sd_out,
        ess,
        kernel_counts,
        s.k0,
        info,
        offset,
        cov_ne=cov_ne,
        sigma_factor=sig_f,
        nis=nis,
        lever_arm_frd_m=np.array(s.theta[TH_LEVER : TH_LEVER + 3]),
    )
    if s.ranges is not None:
        sol.range_weight, sol.satellites = weight, s.ranges.satellites
    if s.ranges is not None and n_p > 1:
        sol.multipath = mp
    sol.out_idx = idx
    return sol


def per_satellite_summary(
    t: np.ndarray, values: np.ndarray, satellites: list[str], high: bool
) -> dict:
    """Per satellite, a share it had over the run (``values`` (K, S): one per output, NaN
    where it was not measured): the mean, the extreme (the largest with ``high``, else the
    smallest), and the seconds it was beyond a half that way, over the outputs at which it
    was measured, and those seconds."""
    dt = np.diff(t, append=t[-1]) if t.size else t
    side, extreme = ("over", "max") if high else ("under", "min")
    out = {}
    for j, name in enumerate(satellites):
        col = values[:, j]
        seen = np.isfinite(col)
        beyond = (col > 0.5) if high else (col < 0.5)
        out[name] = {
            "mean": float(col[seen].mean()) if seen.any() else None,
            extreme: float(getattr(col[seen], extreme)()) if seen.any() else None,
            f"seconds_{side}_half": float(dt[seen & beyond].sum()),
            "seconds_measured": float(dt[seen].sum()),
        }
    return out


def multipath_summary(t: np.ndarray, mp: np.ndarray, satellites: list[str]) -> dict:
    """What the bank's multipath indicators said of each satellite (``mp``: each output's
    weighted share of navigators that hold it in multipath; :func:`per_satellite_summary`,
    the largest and the seconds over a half)."""
    return per_satellite_summary(t, mp, satellites, high=True)


def range_weight_summary(t: np.ndarray, weight: np.ndarray, satellites: list[str]) -> dict:
    """The weight each satellite's pseudoranges took (``weight``: each output's share of
    the full weight; :func:`per_satellite_summary`, the smallest and the seconds under a
    half)."""
    return per_satellite_summary(t, weight, satellites, high=False)


def _sigma_split(s: InsStart) -> dict:
    """How the fixes' reported horizontal σ [m] (median) is split by the filter: its
    Gauss–Markov state's σ and the white σ its position rows take (median; the rest of the
    reported, widened by the IMU clock's uncertainty, floored), which the learnt factor
    scales (:func:`pfnav.pipeline.consistency.gnss_sigma_factor`)."""
    rep = s.fixes.std_ned[:, :2]
    nc = core_states(s.p0.shape[1], s.theta)
    gm = float(s.theta[TH_GNSS_GM_SIGMA]) if gnss_error_index(nc) >= 0 else 0.0
    med = float(np.nanmedian(rep)) if np.isfinite(rep).any() else None
    return {
        "reported_median_m": med,
        "gm_m": gm,
        "white_median_m": float(np.nanmedian(s.fix_std_ned[:, :2])),
    }


def _copy_start(s: InsStart) -> InsStart:
    """A copy of a start's navigator states (the kernel advances them in place)."""
    return replace(
        s, q=s.q.copy(), vel_ned=s.vel_ned.copy(), llh=s.llh.copy(),
        bias_gyro=s.bias_gyro.copy(), p0=s.p0.copy(), log_w=s.log_w.copy(),
    )  # fmt: skip


def line_start(start: InsStart, lines: tuple, final: int) -> tuple:
    """The one-navigator start of the ancestral line that ends in particle ``final``, and the
    heading jitters it met: traced back through the resamplings ``lines`` recorded."""
    n_res = int(lines[5][0])
    res_k, anc, dpsi = lines[2][:n_res], lines[3][:n_res], lines[4][:n_res]
    var = lines[7][:n_res]
    jit = np.empty(n_res)
    cur = final
    for r in range(n_res - 1, -1, -1):  # per resampling, not per sample
        jit[r] = dpsi[r, cur]
        cur = int(anc[r, cur])
    one = replace(
        start,
        q=start.q[cur : cur + 1].copy(),
        vel_ned=start.vel_ned[cur : cur + 1].copy(),
        llh=start.llh[cur : cur + 1].copy(),
        bias_gyro=start.bias_gyro[cur : cur + 1].copy(),
        p0=start.p0[cur : cur + 1].copy(),
        aux0=None if start.aux0 is None else start.aux0[cur : cur + 1].copy(),
        log_w=np.zeros(1),
        rng=np.random.default_rng(0),  # unused: one navigator never resamples
    )
    return one, (res_k.copy(), jit, var.copy())


def _smoothed_rbpf(
    fwd: InsSolution,
    start: InsStart,
    log_w: np.ndarray,
    lines: tuple,
    max_lines: int = 16,
    weight_share: float = 0.999,
) -> InsSolution:
    """The 3-D EKF bank's (``rbpf``) smoother: the RTS smoother run along its heaviest
    surviving ancestral lines, mixed by their final weights. A navigator's only randomness is
    its initial heading and the heading jitters of the resamplings it came through; given
    those its error-state filter is deterministic, so each line is replayed as one navigator
    (the jitters applied where it met them, each recorded as a correction its nominal took,
    its variance added to the heading's as the bank did; the RTS pass takes that addition as
    part of the filtered covariance at the next node) and smoothed as the EKF is. The lines
    holding ``weight_share`` of the final weight are used, at most ``max_lines`` (their
    weights renormalised)."""
    finals, w_line = heaviest_lines(log_w, max_lines, weight_share)
    sols = []
    with progress.task("smoothing the heaviest lines", len(finals), "lines") as done:
        for i, final in enumerate(finals):
            one, jitters = line_start(start, lines, int(final))
            with progress.showing(False):  # one bar for the lines, not one per replay
                sols.append(filter_ins(one, smooth=True, jitters=jitters).smoothed)
            done(i + 1)
    return _mixture(fwd, sols, w_line)


def _mixture(fwd: InsSolution, sols: list[InsSolution], w: np.ndarray) -> InsSolution:
    """The weighted mixture of solutions at the same times: means, and the 15 core standard
    deviations as each solution's own plus the spread of their means (position in NED
    metres about the first, attitude as rotation vectors about the mixture's mean)."""
    from scipy.spatial.transform import Rotation

    from pfnav.nav.earth import radii_array

    ref = sols[0]
    r_n, r_e = radii_array(ref.llh[:, 0])
    h0 = ref.llh[:, 2]

    def ned(llh):  # metres from the first solution's position
        return np.column_stack([
            (llh[:, 0] - ref.llh[:, 0]) * (r_n + h0),
            (llh[:, 1] - ref.llh[:, 1]) * (r_e + h0) * np.cos(ref.llh[:, 0]),
            -(llh[:, 2] - h0),
        ])  # fmt: skip

    r0 = Rotation.from_euler("ZYX", ref.rpy[:, ::-1])
    parts = []
    for sol in sols:
        rv = (Rotation.from_euler("ZYX", sol.rpy[:, ::-1]) * r0.inv()).as_rotvec()
        parts.append(np.hstack([ned(sol.llh), sol.vel_ned, rv, sol.bias_acc, sol.bias_gyro]))
    mean = sum(wi * x for wi, x in zip(w, parts, strict=True))
    var = sum(
        wi * (sol.std[:, :15] ** 2 + (x - mean) ** 2)
        for wi, x, sol in zip(w, parts, sols, strict=True)
    )
    std = np.sqrt(sum(wi * sol.std**2 for wi, sol in zip(w, sols, strict=True)))
    std[:, :15] = np.sqrt(var)
    cov_ne = sum(
        wi * (sol.cov_ne + (x[:, 0] - mean[:, 0]) * (x[:, 1] - mean[:, 1]))
        for wi, x, sol in zip(w, parts, sols, strict=True)
    )
    llh = np.column_stack([
        ref.llh[:, 0] + mean[:, 0] / (r_n + h0),
        ref.llh[:, 1] + mean[:, 1] / ((r_e + h0) * np.cos(ref.llh[:, 0])),
        h0 - mean[:, 2],
    ])  # fmt: skip
    att = Rotation.from_rotvec(mean[:, 6:9]) * r0
    return replace(
        fwd,
        llh=llh,
        vel_ned=mean[:, 3:6],
        rpy=att.as_euler("ZYX")[:, ::-1],
        bias_acc=mean[:, 9:12],
        bias_gyro=mean[:, 12:15],
        std=std,
        ess=np.ones(fwd.t.size),
        cov_ne=cov_ne,
        smoothed=None,
    )


def _smoothed_ins(fwd: InsSolution, idx: np.ndarray, rec: list, p_end: np.ndarray) -> InsSolution:
    """The forward 3-D solution with the RTS-smoothed errors fed back at its output samples
    ``idx``: at a propagation's sample, the smoothed error after its updates; between two,
    interpolated from that to the next one's before its updates (the nominal runs
    continuously between them)."""
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    from pfnav.filters.ins import ins_rts_backward
    from pfnav.nav.earth import radii_array

    rec_p, rec_phi, rec_qd, rec_du, rec_k = rec
    n_rec, n = rec_qd.shape
    before, var_before, pre = (np.empty((n_rec, n)) for _ in range(3))
    cne_before = np.empty(n_rec)
    ins_rts_backward(rec_p, rec_phi, rec_qd, rec_du, p_end, before, var_before, pre, cne_before)
    # after propagation i's updates: the node before propagation i + 1 (the last: the end)
    post = np.vstack([before[1:], np.zeros((1, n))])
    var_post = np.vstack([var_before[1:], np.diag(p_end)[None, :]])
    cne_post = np.append(cne_before[1:], p_end[0, 1])
    i = np.searchsorted(rec_k, idx, side="right") - 1
    e = np.empty((idx.size, n))
    var = np.empty((idx.size, n))
    first = i < 0  # the start, before any propagation
    cne = np.empty(idx.size)
    e[first], var[first], cne[first] = before[0], var_before[0], cne_before[0]
    j = np.clip(i, 0, n_rec - 1)
    nxt = np.minimum(j + 1, n_rec - 1)
    span = np.maximum(rec_k[nxt] - rec_k[j], 1)
    w = np.where(nxt > j, (idx - rec_k[j]) / span, 0.0)[:, None]
    e[~first] = (post[j] + w * (pre[nxt] - post[j]))[~first]
    var[~first] = (var_post[j] + w * (var_post[nxt] - var_post[j]))[~first]
    w1 = w[:, 0]
    cne[~first] = (cne_post[j] + w1 * (cne_post[nxt] - cne_post[j]))[~first]
    # truth = estimate − error, as the filter feeds its own estimates back
    llh = fwd.llh.copy()
    r_n, r_e = radii_array(llh[:, 0])
    llh[:, 0] -= e[:, 0] / (r_n + llh[:, 2])
    llh[:, 1] -= e[:, 1] / ((r_e + llh[:, 2]) * np.cos(llh[:, 0]))
    llh[:, 2] += e[:, 2]
    att = Rotation.from_rotvec(e[:, 6:9]) * Rotation.from_euler("ZYX", fwd.rpy[:, ::-1])
    std = fwd.std.copy()
    std[:, :15] = np.sqrt(var[:, :15])
    return replace(
        fwd,
        llh=llh,
        vel_ned=fwd.vel_ned - e[:, 3:6],
        rpy=att.as_euler("ZYX")[:, ::-1],
        bias_acc=fwd.bias_acc - e[:, 9:12],
        bias_gyro=fwd.bias_gyro - e[:, 12:15],
        std=std,
        ess=np.ones(idx.size),
        cov_ne=cne,
    )


def run_ins(
    cfg: PfnavConfig,
    t: np.ndarray,
    w_frd: np.ndarray,
    f_frd: np.ndarray,
    fixes: Fixes3D,
    method: str,
    outages: list[Outage] | None = None,
    particles: int | None = None,
    seed: int | None = None,
    static: np.ndarray | None = None,
    ranges=None,
) -> InsSolution:
    """Start (:func:`pfnav.pipeline.start_strapdown.start_ins`) and run the EKF
    (``method="ekf"``) or the RBPF (``"rbpf"``) over a log on the run clock [s]: ω [rad/s]
    and f [m/s²] in FRD, the fixes in NED; ``ranges``: tightly coupled on these satellites'
    measurements (:class:`pfnav.gnss.ranges.RangeMeasurements`, run clock)."""
    return filter_ins(
        start_ins(cfg, t, w_frd, f_frd, fixes, method, outages, particles, seed, static, ranges)
    )
