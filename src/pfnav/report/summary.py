"""A run's summary as rows of words and numbers with their units, the same for both models:
the console's table (``pfnav run``) and the HTML report's (:mod:`pfnav.report.html`)."""

from __future__ import annotations

import math

from pfnav.pipeline.consistency import sigma_factor_text

# key, label, unit: the scores of both models (``position_error`` names the kind)
SCORE_ROWS = (
    ("rmse_position_m", "RMSE position, {kind}", " [m]"),
    ("rmse_velocity_mps", "RMSE velocity, {kind}", " [m/s]"),
    ("rmse_position_at_fixes_m", "RMSE position at the fixes used", " [m]"),
    ("rmse_gnss_only_m", "RMSE GNSS alone, the same fixes", " [m]"),
    ("coverage_95_position", "95 % coverage of position", ""),
)


def num(v, spec: str = ".3f", unit: str = "") -> str:
    """A summary number for reading: ``n/a`` for one that is missing, null or not finite (the
    summary writes NaN as null)."""
    if v is None or not isinstance(v, int | float) or not math.isfinite(v):
        return "n/a"
    return f"{v:{spec}}{unit}"


def _filter_row(summary: dict) -> tuple[str, str]:
    if summary.get("model") == "strapdown":
        what = summary.get("filter_description")  # what the name means (rbpf: an EKF bank)
        head = f"{summary['filter']} ({summary['particles']} navigator(s))"
        return "filter", f"{head}: {what}" if what else head
    s = summary["settings"]["filter"]
    if s["method"] in ("pf", "rbpf"):
        return f"{s['method']}: particles / proposal", f"{s['particles']} / {s['proposal']}"
    return "filter", s["method"]


def outage_text(o: dict) -> str:
    """One outage's figures in words: drift, largest error, recovery, the smoother's largest."""
    if o.get("not_scored"):
        return o["not_scored"]
    rec = "never" if o.get("recovery_s") is None else num(o["recovery_s"], ".2f", " s")
    text = (
        f"drift {num(o.get('drift_m'), '.2f', ' m')}, max {num(o.get('max_error_m'), '.2f', ' m')}"
    )
    text += f", recovery {rec}"
    if "smoothed_max_error_m" in o:
        text += f"; smoothed max {num(o['smoothed_max_error_m'], '.2f', ' m')}"
    return text


def _run_time(summary: dict) -> str:
    """The filter's run time, and the kernels' compilation apart when this run compiled
    them (a first run; later ones load them from numba's cache)."""
    text = num(summary.get("runtime_s"), ".3f", " s")
    c = summary.get("compile_s") or 0.0
    if c >= 0.05:
        text += f" (+ {c:.1f} s compiling the kernels, once: numba caches them)"
    return text


def summary_rows(summary: dict) -> list[tuple[str, str]]:
    """The summary's rows (label with its unit in brackets, value) for either model: the
    filter, run time, real-time factor, mount, the errors and coverage, the smoother's, and
    each outage's."""
    rows = [
        _filter_row(summary),
        ("run time", _run_time(summary)),
        ("real-time factor", num(summary.get("real_time_factor"), ".0f", "×")),
    ]
    if "mount_rpy_deg" in summary:
        rpy = " ".join(num(x, ".2f") for x in summary["mount_rpy_deg"])
        rows.append(("mount roll/pitch/yaw [deg]", rpy))
    kind = summary.get("position_error", "along-track")
    for key, label, unit in SCORE_ROWS:
        if key in summary:
            rows.append((label.format(kind=kind) + unit, _score_text(key, summary[key], summary)))
    ci = summary.get("coverage_95_position_interval")
    if ci:
        rows.append((
            "95 % coverage, its 95 % interval",
            f"{num(ci['low'], '.2f')}–{num(ci['high'], '.2f')} "
            f"(~{ci['independent']:.0f} independent samples)",
        ))  # fmt: skip
    for key, label, unit in SCORE_ROWS:
        if key in summary.get("smoothed", {}):
            value = num(summary["smoothed"][key])
            rows.append((f"{label.format(kind=kind)}, smoothed{unit}", value))
    if summary.get("gnss_rejected"):
        text = f"{summary['gnss_rejected']}"
        if summary.get("gnss_outlier_releases"):
            text += f" (lockout released {summary['gnss_outlier_releases']}×)"
        rows.append(("GNSS fixes rejected against the prediction", text))
    if summary.get("gnss_downweighted"):
        rows.append(
            ("GNSS fixes down-weighted (beyond the gate)", f"{summary['gnss_downweighted']}")
        )
    sf_text = sigma_factor_text(summary.get("gnss_sigma_factor"))
    if sf_text:
        rows.append(("fixes' reported σ, calibrated", sf_text))
    for i, o in enumerate(summary.get("outages", [])):
        rows.append((outage_label(i, o), outage_text(o)))
    return rows


def outage_label(i: int, o: dict) -> str:
    """An outage as ``--outage START:LENGTH`` gave it: START seconds after the first fix (the
    report's settings give the same window on the run clock, the figures' time axis)."""
    return f"outage {i + 1}: first fix + {o['start_s']:g} s, for {o['length_s']:g} s"


def _score_text(key: str, value, summary: dict) -> str:
    """A score for reading; the fixes alone scored against themselves (a truth that is the
    fixes given, as on an RTK log: ``truth_is_fixes``, or an exact 0 in a run written before
    that flag) are said to be no comparison rather than printed as a small number."""
    if key == "rmse_gnss_only_m" and isinstance(value, int | float):
        if summary.get("truth_is_fixes") or ("truth_is_fixes" not in summary and value == 0):
            return f"{value:.3f} (the truth is these same fixes: not a comparison)"
    return num(value)


def _ms(v) -> str:
    return num(None if v is None else 1e3 * v, ".1f", " ms")


def _pm(sigma) -> str:
    """ " ± σ" in ms, or nothing where none was found (too few to say how sure)."""
    return "" if sigma is None else f" ± {_ms(sigma)}"


def time_base_rows(info: dict) -> list[tuple[str, str]]:
    """The summary's ``imu_time_base`` in words: how the IMU's samples were put on GPS time,
    the IMU clock's offset found against the fixes (and applied or not, why), and the fixes'
    velocity lag; what is not one of these is listed as it is."""
    info = dict(info)
    rows = []
    if "time_tags" in info:
        rows.append((
            "IMU time",
            f"the sample counter fitted to the time tags {info.pop('time_tags')} "
            f"({info.pop('lines_timed', '?')} lines; residual "
            f"{_ms(info.pop('counter_fit_residual_s', None))}; the IMU clock "
            f"{num(info.pop('clock_rate_error_ppm', None), '+.1f', ' ppm')})",
        ))  # fmt: skip
    elif "imu_time_base" in info:
        rows.append((
            "IMU time",
            f"{info.pop('imu_time_base')} ({info.pop('nav_pvt_intervals_used', '?')} "
            f"intervals; the IMU clock {num(info.pop('clock_rate_error_ppm', None), '+.1f')} "
            "ppm)",
        ))  # fmt: skip
        for k in ("sensor_tick_s", "clock_rates_consistent_ppm", "order_bound_s"):
            info.pop(k, None)
        broken = info.pop("order_violation_s", None)
        if broken is not None:  # no clock line keeps every message between its epochs
            rows.append(("IMU time: the messages' order broken by", _ms(broken)))
    given = info.pop("time_offset_s", 0.0)
    if given:
        rows.append(("IMU time offset given ([imu] time_offset_s)", _ms(given)))
    off = info.pop("residual_offset", None)
    if isinstance(off, dict):
        if off.get("estimated") and "applied_s" in off:
            text = f"{_ms(off['applied_s'])} applied (found {_ms(off.get('found_s'))}"
            text += f"{_pm(off.get('sigma_s'))}, {off.get('method', '')})"
        elif off.get("found_s") is not None:
            text = f"none applied: found {_ms(off['found_s'])}, but {off.get('why', '')}"
        else:
            text = f"none applied: {off.get('why', '')}"
        rows.append(("IMU clock offset against the fixes", text))
    lag = info.pop("gnss_velocity_lag", None)
    if isinstance(lag, dict):
        if lag.get("estimated"):
            text = f"{_ms(lag.get('lag_s'))}{_pm(lag.get('sigma_s'))} ({lag.get('method', '')}"
            text += f", {lag.get('fixes', '?')} fixes)"
        elif "given_s" in lag:
            text = f"{_ms(lag['given_s'])} given ([gnss] velocity_lag_s)"
        else:
            text = f"none: {lag.get('why', '')}"
        rows.append(("fixes' velocity lag behind their positions", text))
    rows.extend((f"IMU time: {k}", str(v)) for k, v in info.items())
    return rows
