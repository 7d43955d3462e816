"""The score stage: a run against its truth, for both models, in one vocabulary — the error
over time (``position_error`` says which: "along-track" for the 1-D model, "horizontal" for
the 3-D one), its RMS (``rmse_position_m``, ``rmse_velocity_mps``), the share of samples inside
the filter's own 95 % region (``coverage_95_position``: ±1.96σ along the track; in 3-D the
χ²₂ ellipse of the north–east covariance, :func:`inside_95_h`), the fixes alone against the
fusion on the same fixes (``rmse_gnss_only_m``, ``rmse_position_at_fixes_m``), and each
outage's drift, largest error and recovery (:func:`pfnav.evaluate.outages.outage_metrics`)."""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from pfnav.evaluate.metrics import coverage, coverage_interval, rmse, truth_at
from pfnav.evaluate.outages import Outage, outage_metrics
from pfnav.io.records import GnssFixes
from pfnav.nav.earth import radii_array
from pfnav.pipeline.types import Fixes3D, FusionRun, InsSolution

R95_PER_SIGMA = float(np.sqrt(-2.0 * np.log(0.05)))  # √χ²₂(0.95) = 2.448: the 95 % circle
CHI2_2_95 = -2.0 * math.log(0.05)  # χ²₂(0.95) = 5.991: the 2-D Gaussian's 95 % ellipse
Z95 = 1.959964  # the 95 % interval of a normal variable: ±1.96σ


def inside_95_h(
    e_n: np.ndarray, e_e: np.ndarray, var_n: np.ndarray, var_e: np.ndarray, cov_ne: np.ndarray
) -> np.ndarray:
    """Whether each horizontal error (north, east [m]) lies in the filter's own 95 % region:
    the ellipse ``eᵀ P⁻¹ e ≤ χ²₂(0.95) = 5.991`` of its 2 × 2 north–east covariance P
    (variances and covariance [m²]). A singular P holds only a zero error."""
    det = var_n * var_e - cov_ne**2
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (var_e * e_n**2 - 2.0 * cov_ne * e_n * e_e + var_n * e_e**2) / det
    return np.where(det > 0.0, q <= CHI2_2_95, (e_n == 0.0) & (e_e == 0.0))


@cache
def _radius_table() -> tuple[np.ndarray, np.ndarray]:
    """g(s) = ρ₉₅/√λ₁ on s = √(λ₂/λ₁) ∈ [0, 1] (1001 nodes). With x = ρ sin(u)/√λ₁ along the
    major axis, ``P(|e| ≤ ρ) = ∫_{−π/2}^{π/2} φ(ρ sin u/√λ₁) (2Φ(ρ cos u/√λ₂) − 1) ρ cos u/√λ₁
    du``: a smooth integrand for any ratio (the substitution removes the square-root ends),
    taken by the midpoint rule on 256 nodes, then bisection on ρ."""
    from scipy.special import ndtr

    s2 = np.linspace(0.0, 1.0, 1001)[:, None]
    u = ((np.arange(256) + 0.5) / 256 * np.pi - 0.5 * np.pi)[None, :]
    su, cu = np.sin(u), np.cos(u)
    lo, hi = np.full(s2.shape[0], Z95), np.full(s2.shape[0], R95_PER_SIGMA * 1.001)
    for _ in range(50):
        rho = (0.5 * (lo + hi))[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            inner = np.where(s2 > 0.0, 2.0 * ndtr(rho * cu / s2) - 1.0, 1.0)
        dens = np.exp(-0.5 * (rho * su) ** 2) / np.sqrt(2.0 * np.pi) * rho * cu
        below = np.sum(dens * inner, axis=1) * (np.pi / 256) < 0.95
        lo = np.where(below, rho[:, 0], lo)
        hi = np.where(below, hi, rho[:, 0])
    return s2[:, 0], 0.5 * (lo + hi)


def radius_95_h(var_n: np.ndarray, var_e: np.ndarray, cov_ne: np.ndarray) -> np.ndarray:
    """The radius [m] of the circle about the estimate that holds 95 % of its 2-D Gaussian
    (north–east variances and covariance [m²]): the scalar bound on the horizontal error
    |e| that the report draws. It lies between 1.96 √λ₁ (all the spread along one axis)
    and 2.448 √λ₁ (a round Gaussian), λ₁ ≥ λ₂ the eigenvalues of P, and is √λ₁ times a
    function of √(λ₂/λ₁) alone, tabulated once (:func:`_radius_table`) and interpolated
    (linear on 1001 nodes: within 1e-6 of the quadrature)."""
    var_n, var_e, cov_ne = np.broadcast_arrays(
        *(np.asarray(v, float) for v in (var_n, var_e, cov_ne))
    )
    mid = 0.5 * (var_n + var_e)
    half = np.sqrt((0.5 * (var_n - var_e)) ** 2 + cov_ne**2)
    l1 = np.maximum(mid + half, 0.0)
    l2 = np.maximum(mid - half, 0.0)
    out = np.full(l1.shape, np.nan)
    ok = np.isfinite(l1) & np.isfinite(l2)
    out[ok & (l1 == 0.0)] = 0.0
    two = ok & (l1 > 0.0)
    grid, g = _radius_table()
    out[two] = np.sqrt(l1[two]) * np.interp(np.sqrt(np.minimum(l2[two] / l1[two], 1.0)), grid, g)
    return out


def score_along_track(run: FusionRun, truth: dict[str, np.ndarray] | None) -> np.ndarray | None:
    """Score an along-track run against ``truth`` (``t`` [s], ``d`` [m], optionally ``v``
    [m/s], on the run's clock and frame) into ``run.summary``; returns the position error [m]
    at the run's output times (None without truth)."""
    run.truth = truth
    if truth is None:
        return None
    res, summary = run.result, run.summary
    d_true = truth_at(res.t, truth["t"], truth["d"])
    ok = np.isfinite(d_true)
    pos, pos_std = run.position()
    err = pos - d_true
    summary["position_error"] = "along-track"
    if run.on_track:
        summary["position_scored"] = (
            "the distance along the fixes' track (d plus the fixes' integration error, "
            "which the truth shares: it is the fixes)"
            if run.truth_on_track and res.track_mean.size == res.t.size
            else "the distance along the fixes' track, its sigma with the fixes' integration "
            "random walk since the first fix (the truth is independent of it)"
            if res.track_mean.size == res.t.size and run.track_rw_density > 0.0
            else "the distance along the fixes' track (the GNSS error a Gauss-Markov one, "
            "which the track does not hold: d)"
            if res.track_mean.size == res.t.size
            else "d"
        )
    summary["rmse_position_m"] = rmse(err[ok])
    if "v" in truth:
        v_err = res.mean[:, 1] - truth_at(res.t, truth["t"], truth["v"])
        summary["rmse_velocity_mps"] = rmse(v_err[ok])
    summary["coverage_95_position"] = coverage(err[ok], pos_std[ok], Z95)
    from scipy.special import erf

    # P(|e'| < |e|) under the filter's N(0, σ²): uniform for an honest σ (a σ of 0: the tail)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = erf(np.abs(err[ok]) / (pos_std[ok] * math.sqrt(2.0)))
    inside = np.abs(err[ok]) <= Z95 * pos_std[ok]  # as coverage_95_position counts them
    summary["coverage_95_position_interval"] = coverage_interval(u, inside)
    # the normalised estimation error squared of the position scored (1 for an honest σ)
    pos_ok = ok & (pos_std > 0.0)
    summary["nees_position"] = float(np.mean((err[pos_ok] / pos_std[pos_ok]) ** 2))
    t_first = float(run.gnss_t[0])
    split = coverage_split(res.t, np.abs(err) <= Z95 * pos_std, ok, run.outages, t_first)
    if split is not None:
        summary["coverage_95_position_split"] = split
    summary["outages"] = scored_outages(res.t[ok], err[ok], run.outages, t_first, res.t[0])
    run.truth_gnss_d = truth_at(run.gnss_t, truth["t"], truth["d"])
    gnss_err = run.gnss_d - run.truth_gnss_d
    # the fixes alone against the fusion on the same samples: the fixes the filter was given
    # (outside the outages, inside the IMU's span), the fusion's error at their times
    same = (
        run.gnss_kept & np.isfinite(gnss_err) & (run.gnss_t >= res.t[0]) & (run.gnss_t <= res.t[-1])
    )
    # the fusion's error at the sample that took each fix (the first at or after it): an
    # interpolation between the sample before (not yet updated) and it would charge the
    # first fix after an outage with a share of the outage's drift (drive0708 --from 200:
    # one fix with ~20 m of it made 0.54 m of RMSE out of 1300 fixes at 5 mm)
    t_ok = res.t[ok]
    took = np.minimum(np.searchsorted(t_ok, run.gnss_t[same], side="left"), t_ok.size - 1)
    fused_at_fixes = err[ok][took]
    summary["rmse_gnss_only_m"] = rmse(gnss_err[same])
    summary["rmse_position_at_fixes_m"] = rmse(fused_at_fixes)
    if run.smoothed is not None:
        sm = run.smoothed
        pos_s, pos_s_std = run.position(sm)
        err_s = pos_s - d_true
        scores = {
            "rmse_position_m": rmse(err_s[ok]),
            "coverage_95_position": coverage(err_s[ok], pos_s_std[ok], Z95),
        }
        split = coverage_split(sm.t, np.abs(err_s) <= Z95 * pos_s_std, ok, run.outages, t_first)
        if split is not None:
            scores["coverage_95_position_split"] = split
        if "v" in truth:
            v_err = sm.mean[:, 1] - truth_at(sm.t, truth["t"], truth["v"])
            scores["rmse_velocity_mps"] = rmse(v_err[ok])
        summary["smoothed"] = scores
        for o, m in zip(run.outages, summary["outages"], strict=True):
            if not m.get("not_scored"):
                m["smoothed_max_error_m"] = window_max(res.t[ok], err_s[ok], o, t_first)
    return err


def coverage_split(
    t: np.ndarray, inside: np.ndarray, ok: np.ndarray, outages: list[Outage], t_first: float
) -> dict | None:
    """The 95 % coverage inside the outage windows and outside them (``inside``: a sample's
    truth in its 95 % region; ``ok``: scored), and the windows' share of the scored samples;
    None without windows. Where the truth is the fixes the filter was fed, outside the
    windows an honest σ (which holds the fixes' own error) covers its distance from those
    same fixes almost surely: the whole run's coverage is then about
    1 − share·(1 − in_outages), beyond 0.99 for any honest filter once the windows hold less
    than a fifth of the run."""
    if not outages:
        return None
    w = np.zeros(t.size, bool)
    for o in outages:
        a, b = o.window(t_first)
        w |= (t >= a) & (t < b)
    n_in, n_out = int((ok & w).sum()), int((ok & ~w).sum())
    return {
        "in_outages": float(np.mean(inside[ok & w])) if n_in else None,
        "outside_outages": float(np.mean(inside[ok & ~w])) if n_out else None,
        "share_in_outages": n_in / max(n_in + n_out, 1),
    }


def window_max(t: np.ndarray, err: np.ndarray, outage: Outage, t_first_fix: float) -> float:
    """The largest |error| [m] inside an outage window (NaN when no sample falls in it)."""
    a, b = outage.window(t_first_fix)
    inside = (t >= a) & (t <= b)
    return float(np.abs(err[inside]).max()) if inside.any() else float("nan")


def smoothed_error(run: FusionRun) -> np.ndarray | None:
    """The smoothed along-track position error [m] at the run's times (None without a
    smoother or a truth)."""
    if run.smoothed is None or run.truth is None:
        return None
    pos = run.position(run.smoothed)[0]
    return pos - truth_at(run.smoothed.t, run.truth["t"], run.truth["d"])


def _error_ne(llh: np.ndarray, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """North and east offsets (K, 2) [m] of positions ``llh`` (rad, rad, m) from ``lat``,
    ``lon`` [rad]."""
    r_n, r_e = radii_array(np.nan_to_num(lat))
    dn = (llh[:, 0] - lat) * r_n
    de = (llh[:, 1] - lon) * r_e * np.cos(lat)
    return np.column_stack([dn, de])


def _distance_h(llh: np.ndarray, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Horizontal distance [m] of positions ``llh`` (rad, rad, m) from ``lat``, ``lon`` [rad]."""
    ne = _error_ne(llh, lat, lon)
    return np.hypot(ne[:, 0], ne[:, 1])


def antenna_llh(sol: InsSolution) -> np.ndarray:
    """The antenna's position (K, 3) (rad, rad, m): the solution's (the IMU's) plus C·l with
    the lever arm the filter used, the point a truth made of GNSS fixes describes (scored at
    the IMU, drive0708's 5 cm lever arm alone read as a 5 cm error at every fix)."""
    lever = sol.lever_arm_frd_m
    if lever is None or not np.any(lever):
        return sol.llh
    from scipy.spatial.transform import Rotation

    from pfnav.nav.earth import radii_array

    ned = Rotation.from_euler("ZYX", sol.rpy[:, ::-1]).apply(np.asarray(lever, float))
    r_n, r_e = radii_array(sol.llh[:, 0])
    out = sol.llh.copy()
    out[:, 0] += ned[:, 0] / (r_n + sol.llh[:, 2])
    out[:, 1] += ned[:, 1] / ((r_e + sol.llh[:, 2]) * np.cos(sol.llh[:, 0]))
    out[:, 2] -= ned[:, 2]
    return out


def horizontal_error_ne(
    sol: InsSolution, truth_t: np.ndarray, truth_llh: np.ndarray, antenna: bool = False
) -> np.ndarray:
    """The north and east components (K, 2) [m] of :func:`horizontal_error`; ``antenna``: of
    the antenna's position (:func:`antenna_llh`), for a truth made of GNSS fixes."""
    t_state = sol.t if sol.time_offset is None else sol.t + sol.time_offset
    lat = truth_at(t_state, truth_t, truth_llh[:, 0])
    lon = truth_at(t_state, truth_t, truth_llh[:, 1])
    return _error_ne(antenna_llh(sol) if antenna else sol.llh, lat, lon)


def coverage_95_h(sol: InsSolution, err_ne: np.ndarray, ok: np.ndarray) -> float:
    """The share of the samples ``ok`` whose horizontal error ``err_ne`` (K, 2) [m] lies in
    the solution's own 95 % ellipse (:func:`inside_95_h`); a solution without the
    north–east covariance is taken as uncorrelated."""
    return float(np.mean(_inside_95(sol, err_ne)[ok]))


def _mahalanobis_h(sol: InsSolution, err_ne: np.ndarray) -> np.ndarray:
    """Per sample: eᵀ P⁻¹ e of the horizontal error in the solution's north–east covariance
    (inf where P is singular and the error not zero, 0 where both are)."""
    cov = sol.cov_ne if sol.cov_ne is not None else np.zeros(sol.t.size)
    var_n, var_e = sol.std[:, 0] ** 2, sol.std[:, 1] ** 2
    e_n, e_e = err_ne[:, 0], err_ne[:, 1]
    det = var_n * var_e - cov**2
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (var_e * e_n**2 - 2.0 * cov * e_n * e_e + var_n * e_e**2) / det
    zero = (e_n == 0.0) & (e_e == 0.0)
    return np.where(det > 0.0, q, np.where(zero, 0.0, np.inf))


def _inside_95(sol: InsSolution, err_ne: np.ndarray) -> np.ndarray:
    """Per sample: is the horizontal error ``err_ne`` inside the solution's 95 % ellipse."""
    cov = sol.cov_ne if sol.cov_ne is not None else np.zeros(sol.t.size)
    return inside_95_h(err_ne[:, 0], err_ne[:, 1], sol.std[:, 0] ** 2, sol.std[:, 1] ** 2, cov)


def horizontal_error(sol: InsSolution, truth_t: np.ndarray, truth_llh: np.ndarray) -> np.ndarray:
    """Horizontal distance [m] of the solution from a truth track (run clock [s]; llh in rad,
    rad, m) interpolated to its times — the times the states describe: with an estimated IMU
    time offset τ, the state the filter holds at its time t is the vehicle's at t + τ
    (``drift_m`` still picks its samples by the filter's own time: before the first fix after
    an outage was used). NaN outside the truth's time span: never scored by clamping."""
    ne = horizontal_error_ne(sol, truth_t, truth_llh)
    return np.hypot(ne[:, 0], ne[:, 1])


def scored_outages(
    t: np.ndarray, err: np.ndarray, outages: list[Outage], t_first_fix: float, start_s: float
) -> list[dict]:
    """``drift_m`` and friends per outage (:func:`pfnav.evaluate.outages.outage_metrics`) on
    the error ``err`` [m] at the filter's times ``t`` [s], for either model. A window that
    opens before the filter has started (``start_s``) tests nothing: its figures are None and
    ``not_scored`` says why."""
    out = []
    ok = np.isfinite(err)
    for o in outages:
        if o.window(t_first_fix)[0] < start_s:
            keys = ("drift_m", "error_at_start_m", "error_after_first_fix_m", "max_error_m")
            m = {"start_s": o.start_s, "length_s": o.length_s, **dict.fromkeys(keys)}
            m["recovery_s"] = None
            m["not_scored"] = f"opens before the filter starts ({start_s:.1f} s)"
            out.append(m)
        else:
            out.append(outage_metrics(t[ok], err[ok], o, t_first_fix))
    return out


def score_outages(
    sol: InsSolution, err_h: np.ndarray, outages: list[Outage], t_first_fix: float
) -> list[dict]:
    """The 3-D solution's :func:`scored_outages` on its horizontal error."""
    return scored_outages(sol.t, err_h, outages, t_first_fix, sol.info["start_s"])


def score_strapdown(
    sol: InsSolution,
    truth: GnssFixes,
    t0: float,
    outages: list[Outage],
    t_first: float,
    fed: Fixes3D | None = None,
) -> tuple[np.ndarray, dict]:
    """The horizontal error [m] of a 3-D solution against the truth's fixes (GPST; ``t0``
    the run's origin, ``t_first`` the first fix on the run clock [s]) and the scores in the
    vocabulary of both models: RMS position (and horizontal velocity, where the truth has
    velocities) after the start, the 95 % coverage, per outage; with ``fed`` (the fixes the
    filter was offered) the fixes alone against the fusion at the fixes it was given."""
    truth_llh = np.stack([np.radians(truth.lat_deg), np.radians(truth.lon_deg), truth.h_m], 1)
    t_truth = truth.t - t0
    # a truth file is a GNSS track: the antenna's, as the fixes are
    err_ne = horizontal_error_ne(sol, t_truth, truth_llh, antenna=True)
    err_h = np.hypot(err_ne[:, 0], err_ne[:, 1])
    ok = (sol.t >= sol.info["start_s"]) & np.isfinite(err_h)
    # the horizontal error inside the solution's own 95 % region: the χ²₂ ellipse of its
    # north–east covariance, so a consistent solution covers 0.95 of its samples whatever
    # the ellipse's shape (the circle of 2.448 × the mean σ did so only for a round one)
    scores = {
        "position_error": "horizontal",
        "rmse_position_m": rmse(err_h[ok]),
        "coverage_95_position": coverage_95_h(sol, err_ne, ok),
    }
    # how sure that share is, from how fast the errors decorrelate (the χ²₂ CDF of each
    # normalised error: exp(−q/2) is the probability of a larger one)
    u = 1.0 - np.exp(-0.5 * _mahalanobis_h(sol, err_ne)[ok])
    scores["coverage_95_position_interval"] = coverage_interval(u, _inside_95(sol, err_ne)[ok])
    if truth.vel_enu_mps is not None:
        t_state = sol.t if sol.time_offset is None else sol.t + sol.time_offset
        v_n = truth_at(t_state, t_truth, truth.vel_enu_mps[:, 1])
        v_e = truth_at(t_state, t_truth, truth.vel_enu_mps[:, 0])
        dv = np.hypot(sol.vel_ned[:, 0] - v_n, sol.vel_ned[:, 1] - v_e)
        good = ok & np.isfinite(dv)
        if good.any():
            scores["rmse_velocity_mps"] = rmse(dv[good])
    scores["outages"] = score_outages(sol, err_h, outages, t_first)
    split = coverage_split(sol.t, _inside_95(sol, err_ne), ok, outages, t_first)
    if split is not None:
        scores["coverage_95_position_split"] = split
    if fed is not None:
        # the same fixes for both figures: those the filter was given (outside the windows,
        # after its start), the fusion's error interpolated to their times
        inside = np.zeros(fed.t.size, bool)
        for o in outages:
            a, b = o.window(t_first)
            inside |= (fed.t >= a) & (fed.t < b)
        lat = truth_at(fed.t, t_truth, truth_llh[:, 0])
        lon = truth_at(fed.t, t_truth, truth_llh[:, 1])
        gnss_err = _distance_h(fed.llh, lat, lon)
        alive = (fed.t >= sol.info["start_s"]) & (fed.t <= sol.t[-1])
        same = ~inside & np.isfinite(gnss_err) & alive
        if same.any():
            scores["rmse_gnss_only_m"] = rmse(gnss_err[same])
            scores["rmse_position_at_fixes_m"] = rmse(np.interp(fed.t[same], sol.t[ok], err_h[ok]))
    return err_h, scores


def shifted_truth(
    truth: GnssFixes, fed: Fixes3D, keep: np.ndarray, t0: float
) -> tuple[GnssFixes, dict]:
    """The truth moved by its constant offset from the fixes fed, and how: the median over
    the fixes the filter was given (``keep``: outside the windows) of fix − truth, north,
    east, down [m]. For a truth on another datum than the fixes (an RTK track, whose base
    station's coordinates carry their own error, against single-point fixes from raw
    measurements: 6.5 m east and 4.9 m north on walk0827); the scores are then of the
    solution's error less that constant, which the summary says (``truth_offset``)."""
    from dataclasses import replace

    t_truth = truth.t - t0
    inside = keep & (fed.t >= t_truth[0]) & (fed.t <= t_truth[-1])
    lat_t = np.radians(np.interp(fed.t, t_truth, truth.lat_deg))
    lon_t = np.radians(np.interp(fed.t, t_truth, truth.lon_deg))
    h_t = np.interp(fed.t, t_truth, truth.h_m)
    r_n, r_e = radii_array(lat_t)
    d_ned = np.column_stack(
        [
            (fed.llh[:, 0] - lat_t) * r_n,
            (fed.llh[:, 1] - lon_t) * r_e * np.cos(lat_t),
            -(fed.llh[:, 2] - h_t),
        ]
    )
    ok = inside & np.isfinite(d_ned).all(axis=1)
    if ok.sum() < 10:
        from pfnav.io.tables import InputError

        raise InputError(
            "--truth-offset estimate: fewer than 10 fixes outside the windows inside the "
            "truth's span"
        )
    off = np.median(d_ned[ok], axis=0)
    lat0 = np.radians(np.median(truth.lat_deg))
    rn0, re0 = radii_array(np.array([lat0]))
    moved = replace(
        truth,
        lat_deg=truth.lat_deg + np.degrees(off[0] / rn0[0]),
        lon_deg=truth.lon_deg + np.degrees(off[1] / (re0[0] * math.cos(lat0))),
        h_m=truth.h_m - off[2],
    )
    info = {
        "ned_m": off.tolist(),
        "method": "median of the fixes fed less the truth, outside the windows; every score "
        "is against the truth moved by it (so the fixes' own constant error is not scored)",
        "fixes": int(ok.sum()),
    }
    return moved, info
