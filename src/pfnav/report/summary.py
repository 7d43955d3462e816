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
            rows.append((label.format(kind=kind) + unit, num(summary[key])))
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
    for o in summary.get("outages", []):
        rows.append((f"outage {o['start_s']:g}+{o['length_s']:g} s", outage_text(o)))
    return rows
