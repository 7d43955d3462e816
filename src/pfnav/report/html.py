"""``report.html``: one self-contained page of a finished run, for either model, read back from
the run's own files (``summary.json``, ``solution.parquet``, ``solution_smoothed.parquet``,
``fixes.csv``, ``figures/*.png``) — so ``pfnav report RUN_DIR`` and ``pfnav run --report``
write the same page.

The page works offline: plotly's JavaScript is written into it once (plotly.py's own copy),
the static figures are inlined as PNG data, and nothing is fetched. Interactive where it helps
(zoom on the track and on the time series, plotly), static where it does not (the paper's
figures, drawn by matplotlib for the run). Long series are thinned to a few thousand points
per trace for the browser; the outage close-ups keep every sample inside their windows."""

from __future__ import annotations

import base64
import html
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from pfnav.evaluate.outages import FIX_OUTSIDE, FIX_USED, FIX_WITHHELD
from pfnav.io.outdir import OutputDir, plan_output
from pfnav.io.tables import InputError
from pfnav.pipeline.score import Z95, radius_95_h
from pfnav.pipeline.write import FIGURES
from pfnav.report.run_files import RunFiles, plane, status_of
from pfnav.report.style import AXIS_COLORS, COLORS
from pfnav.report.summary import num, summary_rows, time_base_rows

# the run's static figures shown on the page: those no interactive figure repeats
STATIC_IN_REPORT = FIGURES[:2]
MAX_POINTS = 4000  # per trace in the whole-run plots: enough to see, light for the browser
CLOSE_UP_PAD_S = 5.0  # seconds shown either side of an outage window


def _rgba(hex_color: str, alpha: float) -> str:
    """``#rrggbb`` as plotly's ``rgba(r, g, b, alpha)``."""
    r, g, b = (int(hex_color[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r}, {g}, {b}, {alpha})"


def _thin(n: int, limit: int = MAX_POINTS) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / limit))))


# ---------------------------------------------------------------------------------- figures


def _shade(fig, windows, **where) -> None:
    """Shade the outage windows; on a single plot each is labelled "outage i". On subplots
    (``where``: ``row``/``col``) they are not: an annotation given no text is drawn by plotly
    as its placeholder, "new text", so none is asked for there."""
    for i, (a, b) in enumerate(windows):
        label = {} if where else {
            "annotation_text": f"outage {i + 1}", "annotation_position": "top left"
        }  # fmt: skip
        fig.add_vrect(
            x0=a, x1=b, fillcolor=COLORS["outage"], opacity=0.15, line_width=0, **label, **where
        )


def _track_figure(r: RunFiles):
    """The track: the fixes given and withheld, the fused and smoothed solutions, the fused
    solution inside each outage; east/north [m] about the first fix. For a 1-D run without a
    map, its along-track position over time."""
    import plotly.graph_objects as go

    fig = go.Figure()
    sol_en = plane(r.sol, r.origin)
    if sol_en is None:  # a simulated along-track log: no map, the distance over time
        t, sl = r.sol["t"], _thin(r.sol["t"].size)
        if r.fixes is not None:
            used = status_of(r.fixes) == FIX_USED
            fig.add_scatter(
                x=r.fixes["t"][used], y=r.fixes["d"][used], mode="markers", name="GNSS fixes",
                marker={"size": 4, "color": COLORS["fixes"]},
            )  # fmt: skip
        fig.add_scatter(
            x=t[sl], y=r.sol["d"][sl], mode="lines", name="fused", line={"color": COLORS["fused"]}
        )
        if r.smoothed is not None:
            fig.add_scatter(
                x=r.smoothed["t"][sl], y=r.smoothed["d"][sl], mode="lines", name="smoothed",
                line={"color": COLORS["smoothed"], "dash": "dot"},
            )  # fmt: skip
        _shade(fig, r.windows)
        fig.update_layout(
            title="Along-track position (no map: a simulated along-track log)",
            xaxis_title="time [s]",
            yaxis_title="distance along the track [m]",
        )
        return fig
    e, n = sol_en
    if r.fixes is not None:
        f_en = plane(r.fixes, r.origin)
        if f_en is not None:
            status = status_of(r.fixes)
            for code, name, color, symbol in (
                (FIX_USED, "GNSS fixes given", COLORS["fixes"], "circle"),
                (FIX_WITHHELD, "GNSS fixes withheld (outages)", COLORS["withheld"], "x"),
                (
                    FIX_OUTSIDE,
                    "GNSS fixes outside the IMU's span",
                    COLORS["outside"],
                    "circle-open",
                ),
            ):
                mask = status == code
                if mask.any():
                    fig.add_scatter(
                        x=f_en[0][mask], y=f_en[1][mask], mode="markers", name=name,
                        marker={"size": 4, "color": color, "symbol": symbol},
                    )  # fmt: skip
    sl = _thin(e.size)
    fig.add_scatter(x=e[sl], y=n[sl], mode="lines", name="fused", line={"color": COLORS["fused"]})
    if r.smoothed is not None:
        s_en = plane(r.smoothed, r.origin)
        if s_en is not None:
            fig.add_scatter(
                x=s_en[0][sl], y=s_en[1][sl], mode="lines", name="smoothed",
                line={"color": COLORS["smoothed"], "dash": "dot"},
            )  # fmt: skip
    t = r.sol["t"]
    for i, (a, b) in enumerate(r.windows):
        inside = (t >= a) & (t < b)
        if inside.any():
            fig.add_scatter(
                x=e[inside], y=n[inside], mode="lines", name=f"fused in outage {i + 1}",
                line={"color": COLORS["outage"], "width": 4},
            )  # fmt: skip
    shown = ["the fixes"] if r.fixes is not None else []
    shown.append("the fused solution")
    if r.smoothed is not None:
        shown.append("the smoothed solution")
    if r.windows:
        shown.append("the outages")
    what = ", ".join(shown[:-1]) + " and " + shown[-1] if len(shown) > 1 else shown[0]
    fig.update_layout(
        title=f"Track: {what} (east/north about the first fix)",
        xaxis_title="east [m]",
        yaxis_title="north [m]",
        yaxis={"scaleanchor": "x", "scaleratio": 1},
        height=620,
    )
    return fig


def _sigma95(r: RunFiles, cols: dict) -> np.ndarray:
    """The 95 % bound [m] of the error this solution claims: 1.96σ along the track; in 3-D
    the radius of the circle about the estimate that holds 95 % of its 2-D Gaussian (from
    ``n_std``, ``e_std`` and the north–east covariance ``cov_ne``; a solution written before
    that column was, as uncorrelated) — :func:`pfnav.pipeline.score.radius_95_h`."""
    if r.kind == "horizontal":
        cov = cols["cov_ne"] if "cov_ne" in cols else np.zeros_like(cols["n_std"])
        return radius_95_h(cols["n_std"] ** 2, cols["e_std"] ** 2, cov)
    # the σ the score judged the error by (the track's with its walk: FusionRun.position)
    return Z95 * (cols["error_position_std_m"] if "error_position_std_m" in cols else cols["d_std"])


def _bound_label(r: RunFiles) -> str:
    """What the 95 % bound line is, for the legend."""
    if r.kind == "horizontal":
        return "95 % bound: radius of the circle holding 95 % of the filter's 2-D Gaussian"
    return "95 % bound: ±1.96σ (filter's σ)"


def _error_figure(r: RunFiles):
    """The position error against the truth over the whole run, with the filter's own 95 %
    bound, the smoothed error, the outages shaded; None without a truth."""
    import plotly.graph_objects as go

    if "error_position_m" not in r.sol:
        return None
    t, sl = r.sol["t"], _thin(r.sol["t"].size)
    err = r.sol["error_position_m"]
    bound = _sigma95(r, r.sol)
    fig = go.Figure()
    fig.add_scatter(
        x=t[sl], y=bound[sl], mode="lines", name=_bound_label(r),
        line={"color": COLORS["fused"], "width": 1, "dash": "dash"},
    )  # fmt: skip
    if r.kind != "horizontal":
        fig.add_scatter(
            x=t[sl], y=-bound[sl], mode="lines", showlegend=False,
            line={"color": COLORS["fused"], "width": 1, "dash": "dash"},
        )  # fmt: skip
    fig.add_scatter(
        x=t[sl], y=err[sl], mode="lines", name="fused error",
        line={"color": COLORS["fused"], "width": 1.2},
    )  # fmt: skip
    if r.smoothed is not None and "error_position_m" in r.smoothed:
        fig.add_scatter(
            x=r.smoothed["t"][sl], y=r.smoothed["error_position_m"][sl], mode="lines",
            name="smoothed error", line={"color": COLORS["smoothed"], "width": 1.2},
        )  # fmt: skip
    _shade(fig, r.windows)
    fig.update_layout(
        title=f"Position error against the truth ({r.kind})",
        xaxis_title="time [s]",
        yaxis_title=f"{r.kind} error [m]",
        xaxis={"rangeslider": {"visible": True}},
        height=460,
    )
    return fig


def _outage_figure(r: RunFiles):
    """Each outage close up: |error| forward and smoothed against the filter's own 95 % bound,
    every sample from a little before the window to a little after; None without truth or
    outages."""
    from plotly.subplots import make_subplots

    if "error_position_m" not in r.sol or not r.windows:
        return None
    k = len(r.windows)
    ncol = min(k, 3)
    nrow = int(np.ceil(k / ncol))
    scored = r.summary.get("outages", [])
    titles = []
    for i, (a, b) in enumerate(r.windows):
        o = scored[i] if i < len(scored) else {}
        drift = num(o.get("drift_m"), ".2f", " m")
        titles.append(
            f"outage {i + 1}: {b - a:g} s" + ("" if drift == "n/a" else f", drift {drift}")
        )
    fig = make_subplots(rows=nrow, cols=ncol, subplot_titles=titles)
    t = r.sol["t"]
    err = np.abs(r.sol["error_position_m"])
    bound = _sigma95(r, r.sol)
    for i, (a, b) in enumerate(r.windows):
        row, col = i // ncol + 1, i % ncol + 1
        sel = (t >= a - CLOSE_UP_PAD_S) & (t <= b + CLOSE_UP_PAD_S)
        first = i == 0
        fig.add_scatter(
            x=t[sel], y=err[sel], mode="lines", name="|fused error|", row=row, col=col,
            line={"color": COLORS["fused"]}, legendgroup="f", showlegend=first,
        )  # fmt: skip
        fig.add_scatter(
            x=t[sel], y=bound[sel], mode="lines", name="95 % bound", row=row, col=col,
            line={"color": COLORS["fused"], "dash": "dash", "width": 1}, legendgroup="b",
            showlegend=first,
        )  # fmt: skip
        if r.smoothed is not None and "error_position_m" in r.smoothed:
            ts = r.smoothed["t"]
            ss = (ts >= a - CLOSE_UP_PAD_S) & (ts <= b + CLOSE_UP_PAD_S)
            fig.add_scatter(
                x=ts[ss], y=np.abs(r.smoothed["error_position_m"][ss]), mode="lines",
                name="|smoothed error|", row=row, col=col, legendgroup="s", showlegend=first,
                line={"color": COLORS["smoothed"]},
            )  # fmt: skip
            fig.add_scatter(
                x=ts[ss], y=_sigma95(r, r.smoothed)[ss], mode="lines", row=row, col=col,
                name="95 % bound, smoothed", legendgroup="sb", showlegend=first,
                line={"color": COLORS["smoothed"], "dash": "dash", "width": 1},
            )  # fmt: skip
        fig.add_vrect(
            x0=a, x1=b, fillcolor=COLORS["outage"], opacity=0.15, line_width=0, row=row, col=col
        )
        fig.update_xaxes(title_text="time [s]", row=row, col=col)
        fig.update_yaxes(title_text="error [m]", row=row, col=col)
    fig.update_layout(
        title=f"Each outage: the {r.kind} error and the filter's own 95 % bound",
        height=340 * nrow + 80,
    )
    return fig


def _sensor_figure(r: RunFiles):
    """The sensor errors the filter estimated, each with its ±σ band: the accelerometer and
    gyro biases (3-D), or the accelerometer bias and scale factor (1-D)."""
    from plotly.subplots import make_subplots

    c = r.sol
    # one colour and one legend entry per axis (the two panels' x are both forward), or per
    # quantity in 1-D (b and S each their own)
    axes = {"x": "x (forward)", "y": "y (right)", "z": "z (down)"}
    if r.model == "strapdown":
        panels = [
            ("accelerometer bias [m/s²]", [(f"ba_{a}", f"ba_{a}_std", axes[a]) for a in "xyz"]),
            ("gyro bias [deg/s]", [(f"bg_{a}_dps", f"bg_{a}_std_dps", axes[a]) for a in "xyz"]),
        ]
    else:
        panels = [
            ("accelerometer bias b [m/s²]", [("b", "b_std", "accelerometer bias b")]),
            ("scale factor S", [("S", "S_std", "scale factor S")]),
        ]
    panels = [(title, [q for q in qs if q[0] in c]) for title, qs in panels]
    panels = [p for p in panels if p[1]]
    if not panels:
        return None
    fig = make_subplots(
        rows=len(panels), cols=1, shared_xaxes=True, subplot_titles=[p[0] for p in panels]
    )
    t, sl = c["t"], _thin(c["t"].size)
    palette = AXIS_COLORS
    seen: set[str] = set()
    for row, (_, qs) in enumerate(panels, start=1):
        for j, (key, std, label) in enumerate(qs):
            m, s = c[key][sl], c[std][sl]
            color = palette[(j if r.model == "strapdown" else row - 1) % 3]
            fig.add_scatter(
                x=np.concatenate([t[sl], t[sl][::-1]]), y=np.concatenate([m + s, (m - s)[::-1]]),
                fill="toself", fillcolor=_rgba(color, 0.15), line={"width": 0},
                hoverinfo="skip", showlegend=False, legendgroup=label, row=row, col=1,
            )  # fmt: skip
            fig.add_scatter(
                x=t[sl], y=m, mode="lines", name=label, line={"color": color}, row=row, col=1,
                legendgroup=label, showlegend=label not in seen,
            )  # fmt: skip
            seen.add(label)
    _shade(fig, r.windows, row="all", col=1)
    fig.update_xaxes(title_text="time [s]", row=len(panels), col=1)
    fig.update_layout(
        title="Sensor errors the filter estimated (band: ±σ)", height=300 * len(panels) + 100
    )
    return fig


def _consistency_table(s: dict) -> list[str]:
    """The summary's ``consistency`` section (3-D) as a table, one row per aiding kind."""
    c = s.get("consistency") or {}
    kinds = [(k, v) for k, v in c.items() if isinstance(v, dict)]
    if not kinds:
        return []
    head = (
        "<tr><th>aiding</th><th>updates</th><th>NIS/dof</th><th>windows outside χ² 95 %</th>"
        "<th>σ factor final (min–max)</th><th>down-weighted</th></tr>"
    )
    body = "".join(
        f"<tr><td>{html.escape(k)}</td><td>{v['updates']}</td><td>{v['nis_per_dof']:.2f}</td>"
        f"<td>{_words(v['windows_outside_chi2_95'])} of {v['windows']}</td>"
        f"<td>{v['sigma_factor_final']:.2f} ({v['sigma_factor_min']:.2f}–"
        f"{v['sigma_factor_max']:.2f})</td><td>{v.get('downweighted', '')}</td></tr>"
        for k, v in kinds
    )
    note = (
        f'<p class="note">Windows of {c.get("window_s", 30):g} s. NHC and ZUPT run at 10 Hz '
        "and their errors are correlated from one update to the next: read their mean NIS, "
        "not their windows.</p>"
    )
    return ["<h2>Consistency</h2>", f"<table>{head}{body}</table>", note]


def _consistency_figure(r: RunFiles):
    """The 3-D filter's consistency monitor: each aiding kind's learnt σ factor (√λ̂ on its
    declared σ) and the fixes' NIS per degree of freedom over the trailing window, with 1
    (a consistent filter's mean) marked."""
    from plotly.subplots import make_subplots

    c = r.sol
    scales = [k for k in c if k.endswith("_sigma_scale")]
    if not scales:
        return None
    fig = make_subplots(
        rows=2, cols=1, shared_xaxes=True,
        subplot_titles=(
            "σ factor learnt on each aiding kind's declared σ (√λ̂)",
            "NIS per degree of freedom, trailing 30 s (1: consistent)",
        ),
    )  # fmt: skip
    t, sl = c["t"], _thin(c["t"].size)
    for k in scales:
        fig.add_scatter(
            x=t[sl], y=c[k][sl], mode="lines", name=k[: -len("_sigma_scale")], row=1, col=1
        )
    for k, label in (("nis_pos", "fixes' positions"), ("nis_vel", "fixes' velocities")):
        if k in c:
            y = np.where(c.get(f"{k}_dof", c[k]) > 0, c[k], np.nan)  # gaps: no update in it
            fig.add_scatter(x=t[sl], y=y[sl], mode="lines", name=label, row=2, col=1)
    fig.add_hline(y=1.0, line={"dash": "dot", "color": "grey"}, row=2, col=1)
    _shade(fig, r.windows, row="all", col=1)
    fig.update_yaxes(type="log", row=1, col=1)
    fig.update_yaxes(type="log", row=2, col=1)
    fig.update_xaxes(title_text="time [s]", row=2, col=1)
    fig.update_layout(title="Consistency: the noise scales learnt and the innovations", height=700)
    return fig


def _consistency_figure_1d(r: RunFiles):
    """The 1-D consistency monitor: each fix's NIS against the filter, its mean over the
    summary's windows with the χ²₁ 95 % band for their counts, and the σ factor the fixes
    were used with (the online scale; above it, a down-weighted fix)."""
    from plotly.subplots import make_subplots
    from scipy.stats import chi2

    f = r.fixes
    if r.model != "along-track" or f is None or "nis" not in f:
        return None
    ok = np.isfinite(f["nis"])
    if not ok.any():
        return None
    t, nis, fac = f["t"][ok], f["nis"][ok], f["sigma_factor"][ok]
    win = float(r.summary.get("consistency", {}).get("gnss_position", {}).get("window_s", 30.0))
    k = np.floor((t - t[0]) / win).astype(np.int64)
    n = np.bincount(k)
    has = n > 0
    mid = (np.flatnonzero(has) + 0.5) * win + t[0]
    mean = np.bincount(k, weights=nis)[has] / n[has]
    lo, hi = chi2.ppf(0.025, n[has]) / n[has], chi2.ppf(0.975, n[has]) / n[has]
    fig = make_subplots(
        rows=2, cols=1, shared_xaxes=True,
        subplot_titles=["NIS of the fixes (log scale)", "σ factor the fixes were used with"],
    )  # fmt: skip
    sl = _thin(t.size)
    fig.add_scatter(x=t[sl], y=nis[sl], mode="markers", marker={"size": 3, "color": "#999"},
                    name="fix NIS", row=1, col=1)  # fmt: skip
    fig.add_scatter(
        x=np.concatenate([mid, mid[::-1]]), y=np.concatenate([hi, lo[::-1]]), fill="toself",
        fillcolor=COLORS["sigma"], line={"width": 0}, hoverinfo="skip", name="χ² 95 % band",
        row=1, col=1,
    )  # fmt: skip
    fig.add_scatter(x=mid, y=mean, mode="lines+markers", name=f"mean over {win:g} s",
                    line={"color": "#1f77b4"}, row=1, col=1)  # fmt: skip
    fig.add_scatter(x=t[sl], y=fac[sl], mode="lines", name="σ factor",
                    line={"color": "#d62728"}, row=2, col=1)  # fmt: skip
    fig.update_yaxes(type="log", row=1, col=1)
    _shade(fig, r.windows, row="all", col=1)
    fig.update_xaxes(title_text="time [s]", row=2, col=1)
    fig.update_layout(title="Consistency of the fixes (1-D monitor)", height=650)
    return fig


# ------------------------------------------------------------------------------------- page


def _table(rows: list[tuple[str, str]], head: tuple[str, str] = ("quantity", "value")) -> str:
    body = "".join(
        f"<tr><td>{html.escape(str(a))}</td><td>{html.escape(str(b))}</td></tr>" for a, b in rows
    )
    return f"<table><thead><tr><th>{head[0]}</th><th>{head[1]}</th></tr></thead>{body}</table>"


def _words(v) -> str:
    """A summary value for a table cell: a dict as ``key: value`` pairs, numbers rounded."""
    if isinstance(v, dict):
        return "; ".join(
            f"{k}: ({_words(x)})" if isinstance(x, dict) else f"{k}: {_words(x)}"
            for k, x in v.items()
        )
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return " ".join(_words(x) for x in v)
    return str(v)


def _settings_rows(r: RunFiles) -> list[tuple[str, str]]:
    s = r.summary
    rows = [("model", f"{r.model} ({s.get('model_reason', 'as asked')})")]
    for k, v in (s.get("inputs") or {}).items():
        if v is not None and k != "time_origin_gpst_s":
            rows.append((f"input: {k}", v))
    for key, label in (
        ("filter", "filter"),
        ("filter_description", "filter, what it is"),
        ("particles", "navigators"),
        ("states", "error states"),
        ("gnss_degrade", "fixes degraded (--gnss-degrade)"),
        ("aiding", "aiding"),
    ):
        if s.get(key) is not None:
            rows.append((label, _words(s[key])))
    if "mount_rpy_deg" in s:
        how = s.get("mount_estimate") or {}
        how = how.get("method", "") if isinstance(how, dict) else ""
        if s.get("mount_estimated") is not None:
            how = "estimated" if s["mount_estimated"] else "configured"
        rpy = " ".join(f"{x:.2f}" for x in s["mount_rpy_deg"])
        rows.append(("mount roll/pitch/yaw [deg]", f"{rpy} ({how})" if how else rpy))
    base = s.get("imu_time_base") or {}
    if isinstance(base, dict) and base:
        rows.extend(time_base_rows(base))
    f = s.get("settings", {}).get("filter")
    if f:
        rows.append(("filter settings", _words(f)))
    scored = s.get("outages") or []
    for i, (a, b) in enumerate(r.windows):
        # the figures' time axis is the run clock; --outage counts
        # from the first fix, as the summary's rows do
        text = f"{a:.2f} to {b:.2f} s on the run clock (the time axis of the figures)"
        if i < len(scored) and "start_s" in scored[i]:
            text += f"; {scored[i]['start_s']:g} s after the first fix"
        rows.append((f"outage {i + 1}", text))
    rows.append(("smoothed", "yes" if r.smoothed is not None else "no (pfnav run --smooth)"))
    return rows


def _sample_rows(r: RunFiles) -> list[tuple[str, str]]:
    """What each reader read, used and skipped (with why), and the fixes the outages took."""
    rows = []
    for source, c in (r.summary.get("samples") or {}).items():
        if not isinstance(c, dict):
            continue
        parts = [f"read {c.get('read', '?')}"]
        if "used" in c:
            parts.append(f"used {c['used']}")
        skipped = c.get("skipped") or {}
        n_skip = sum(v for v in skipped.values() if isinstance(v, int | float))
        parts.append(
            f"skipped {n_skip}"
            + (" (" + ", ".join(f"{k}: {v}" for k, v in skipped.items()) + ")" if skipped else "")
        )
        if c.get("removed_by_outage"):
            parts.append(f"withheld by the outages {c['removed_by_outage']}")
        rows.append((source, "; ".join(parts)))
    return rows


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    name = html.escape(path.stem.replace("_", " "))
    return (
        f'<figure class="static"><img alt="{name}" src="data:image/png;base64,{data}">'
        f"<figcaption>{name}</figcaption></figure>"
    )


CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0; }
td, th { border: 1px solid #ddd; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
td:last-child { font-variant-numeric: tabular-nums; }
th { background: #f4f4f4; }
.plot { margin: 1em 0; }
figure.static img { max-width: 100%; border: 1px solid #eee; }
.note { color: #666; font-size: 0.9em; }
"""


def render_report(run_dir: str | Path) -> str:
    """The page of the run in ``run_dir`` as one HTML string (see the module notes)."""
    import plotly.io as pio
    import plotly.offline

    r = RunFiles(Path(run_dir))
    figs = [
        ("track", _track_figure(r)),
        ("error", _error_figure(r)),
        ("outages", _outage_figure(r)),
        ("sensor-errors", _sensor_figure(r)),
        ("consistency", _consistency_figure(r)),
        ("consistency-1d", _consistency_figure_1d(r)),
    ]
    config = {"displaylogo": False, "responsive": True}
    plots = []
    for name, fig in figs:
        if fig is None:
            continue
        fig.update_layout(template="plotly_white", margin={"t": 60, "l": 60, "r": 20, "b": 50})
        plots.append(
            f'<section class="plot" id="{name}">'
            + pio.to_html(
                fig, full_html=False, include_plotlyjs=False, config=config, div_id=f"fig-{name}"
            )
            + "</section>"
        )
    s = r.summary
    title = f"pfnav run — {r.model} model, {s.get('filter', '')}"
    missing = []
    if "error_position_m" not in r.sol:
        missing.append("no truth was given (--truth): no errors to show")
    if r.fixes is None:
        missing.append("no fixes.csv (a run of an older pfnav): the track shows no fixes")
    # the static figures the interactive ones do not show: the paper's posterior and its
    # states against the truth (1-D); the others are the same plots for print, in figures/
    images = [r.dir / "figures" / n for n in STATIC_IN_REPORT if (r.dir / "figures" / n).is_file()]
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{CSS}</style>",
        # plotly.js, written in once: the page fetches nothing
        f'<script type="text/javascript">{plotly.offline.get_plotlyjs()}</script>',
        "</head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<p class="note">{html.escape(str(r.dir))} — written by pfnav {version("pfnav")} on '
        f"{time.strftime('%Y-%m-%d %H:%M:%S')}</p>",
        *(f'<p class="note">{html.escape(m)}</p>' for m in missing),
        "<h2>Summary</h2>",
        _table(summary_rows(s)),
        *_consistency_table(s),
        "<h2>Settings and inputs</h2>",
        _table(_settings_rows(r), ("setting", "value")),
        "<h2>What was read, used and skipped</h2>",
        _table(_sample_rows(r), ("source", "samples")),
        "<h2>Figures</h2>",
        '<p class="note">Drag to zoom, double-click to reset; click a legend entry to hide it. '
        "Long series are thinned for the page; the outage close-ups show every sample.</p>",
        *plots,
    ]
    if images:
        parts.append("<h2>The paper's figures</h2>")
        parts.append(
            '<p class="note">Drawn for this run: the posterior of the position at the '
            "snapshot times and the states against the truth. The run's other static figures "
            "(the plots above, for print) are in its figures/ folder.</p>"
        )
        parts.extend(_image(p) for p in images)
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(run_dir: str | Path | OutputDir) -> Path:
    """Write ``report.html`` into the finished run's folder ``run_dir``; returns its path. A
    ``report.html`` there that pfnav did not write (or that was changed since) is left alone:
    the report is refused before it is drawn (:mod:`pfnav.io.outdir`). Given the run's own
    :class:`~pfnav.io.outdir.OutputDir` (``pfnav run --report``), it writes through it.

    Raises
    ------
    InputError
        One line when ``run_dir`` holds no run, or its ``report.html`` is not pfnav's."""
    od = run_dir
    if not isinstance(od, OutputDir):
        p = Path(run_dir)
        if not (p / "summary.json").is_file():
            raise InputError(f"{p}: no summary.json here (not the --out folder of a run)")
        od = plan_output(p, "report", ["report.html"])
    return od.write_text("report.html", render_report(od.root))
