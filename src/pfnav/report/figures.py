"""The paper's four figures of a 1-D run, and the study's, drawn from what the run wrote
(:class:`~pfnav.report.run_files.RunFiles`: the solution, the fixes, the summary, the
posterior at the snapshot times), with the truth's states where the truth is a simulated
drive's."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pfnav.evaluate.outages import FIX_USED, end_index  # noqa: E402
from pfnav.pipeline.score import Z95  # noqa: E402
from pfnav.pipeline.write import FIGURES  # noqa: E402  (the run's outputs are named there)
from pfnav.report.run_files import RunFiles, status_of  # noqa: E402
from pfnav.report.style import COLORS  # noqa: E402

BAND = "95 % (±1.96σ)"


def _shade_outages(ax, r: RunFiles) -> None:
    for i, (a, b) in enumerate(r.windows):
        ax.axvspan(
            a, b, color=COLORS["outage"], alpha=0.15, lw=0, zorder=0,
            label="GNSS outage" if i == 0 else None,
        )  # fmt: skip


def fig1_posterior(r: RunFiles, path: Path) -> None:
    """Posterior of position at the snapshot times: a weighted histogram of the particles, or
    the Gaussian (mixture) density of a Kalman filter or RBPF."""
    snaps = r.posterior()
    n = max(len(snaps), 1)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), squeeze=False)
    for ax, (ts, snap) in zip(axes[0], sorted(snaps.items()), strict=False):
        if snap[0] == "particles":
            _, d, w = snap
            mean = float(np.sum(w * d))
            bins = max(10, min(60, int(np.sqrt(d.size)) * 2))
            ax.hist(d - mean, bins=bins, weights=w, density=True, color=COLORS["fused"], alpha=0.7)
            ax.set_title(f"t = {ts:g} s, N = {d.size}")
        else:
            _, w, mu, sd = snap
            mean = float(np.sum(w * mu))
            spread = np.sqrt(np.sum(w * (sd**2 + (mu - mean) ** 2)))
            xg = np.linspace(-4 * spread, 4 * spread, 400)
            dens = np.zeros_like(xg)
            for wi, mi, si in zip(w, mu, sd, strict=True):
                if si > 0:
                    dens += (
                        wi * np.exp(-0.5 * ((xg + mean - mi) / si) ** 2) / (si * np.sqrt(2 * np.pi))
                    )
            ax.fill_between(xg, dens, color=COLORS["fused"], alpha=0.5)
            ax.set_title(f"t = {ts:g} s, {w.size} Gaussian(s)")
        ax.set_xlabel("position − posterior mean [m]")
        if "error_position_m" in r.sol:
            # the truth from the posterior mean: minus the error then (estimate − truth)
            e = float(np.interp(ts, r.sol["t"], r.sol["error_position_m"]))
            ax.axvline(-e, color="k", ls="--", label="truth")
            ax.legend(loc="upper right", fontsize=8)
    axes[0][0].set_ylabel("posterior density [1/m]")
    if not snaps:
        axes[0][0].text(0.5, 0.5, "no snapshot times inside the data", ha="center")
    fig.suptitle("Fig. 1 — posterior of the along-track position")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig2_states(r: RunFiles, path: Path) -> None:
    """Acceleration, bias and scale-factor estimates with their 95 % band, against the
    truth's where it has them."""
    c, filt = r.sol, r.summary.get("filter", "")
    truth = r.truth_states() or {}
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    spec = [("a", "acceleration [m/s²]", 1.0), ("b", "bias [m/s²]", 1.0)]
    spec.append(("S", "scale-factor error [%]", 100.0))
    for ax, (name, label, scale) in zip(axes, spec, strict=True):
        m, s = c[name] * scale, c[f"{name}_std"] * scale
        ax.fill_between(c["t"], m - Z95 * s, m + Z95 * s, color=COLORS["fused"], alpha=0.25,
                        label=BAND)  # fmt: skip
        ax.plot(c["t"], m, color=COLORS["fused"], lw=1, label=f"{filt} estimate")
        if name in truth:
            ax.plot(truth["t"], truth[name] * scale, "k--", lw=1, label="truth")
        _shade_outages(ax, r)
        ax.set_ylabel(label)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Fig. 2 — IMU states estimated ({filt})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _error(cols: dict) -> tuple[np.ndarray, np.ndarray]:
    """A solution's error against the truth and the σ the score judged it by."""
    sd = cols["error_position_std_m"] if "error_position_std_m" in cols else cols["d_std"]
    return cols["error_position_m"], sd


def _plot_smoothed(ax, r: RunFiles, lo: float = -np.inf, hi: float = np.inf) -> None:
    """The smoothed error and its 95 % band, where the run has a smoother and a truth."""
    sm = r.smoothed
    if sm is None or "error_position_m" not in sm:
        return
    sel = (sm["t"] >= lo) & (sm["t"] <= hi)
    e, s = _error(sm)
    t, e, s = sm["t"][sel], e[sel], s[sel]
    ax.fill_between(t, e - Z95 * s, e + Z95 * s, color=COLORS["smoothed"], alpha=0.15,
                    label=f"smoothed {BAND}")  # fmt: skip
    ax.plot(t, e, color=COLORS["smoothed"], lw=1.0, label="smoothed")


def fig3_position(r: RunFiles, path: Path) -> None:
    """Position error of the fused estimate and of GNSS alone (or position, without truth)."""
    c, f = r.sol, r.fixes
    fig, ax = plt.subplots(figsize=(8, 4))
    if "error_position_m" in c:
        err, sd = _error(c)
        if f is not None and "error_m" in f:
            used = status_of(f) == FIX_USED
            ax.plot(f["t"][used], f["error_m"][used], ".", ms=2, color=COLORS["fixes"],
                    label="GNSS alone")  # fmt: skip
            if (~used).any():
                ax.plot(f["t"][~used], f["error_m"][~used], ".", ms=2,
                        color=COLORS["withheld"], label="GNSS withheld")  # fmt: skip
        ax.plot(c["t"], err, color=COLORS["fused"], lw=1.2,
                label=f"{r.summary.get('filter', '')} fused")  # fmt: skip
        ax.fill_between(c["t"], -Z95 * sd, Z95 * sd, color=COLORS["fused"], alpha=0.15,
                        label=BAND)  # fmt: skip
        _plot_smoothed(ax, r)
        ax.set_ylabel("position error [m]")
    else:
        if f is not None:
            ax.plot(f["t"], f["d"], ".", ms=2, color=COLORS["fixes"], label="GNSS")
        ax.plot(c["t"], c["d"], color=COLORS["fused"], lw=1.2, label="fused")
        ax.set_ylabel("along-track position [m]")
    _shade_outages(ax, r)
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Fig. 3 — along-track position")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig4_outage(r: RunFiles, path: Path) -> None:
    """The first outage: error through it, its drift marked, and an enlarged recovery."""
    c = r.sol
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [2, 1]})
    if not r.windows or "error_position_m" not in c:
        msg = "no outage" if not r.windows else "no truth to score against"
        for a in (ax, zoom):
            a.text(0.5, 0.5, msg, ha="center", va="center", transform=a.transAxes)
    else:
        a0, a1 = r.windows[0]
        err, sd = _error(c)
        t = c["t"]
        sel = (t >= a0 - 10) & (t <= a1 + 20)
        for axis in (ax, zoom):
            axis.fill_between(t[sel], err[sel] - Z95 * sd[sel], err[sel] + Z95 * sd[sel],
                              color=COLORS["fused"], alpha=0.2, label=BAND)  # fmt: skip
            axis.plot(t[sel], err[sel], color=COLORS["fused"], label="error")
            _plot_smoothed(axis, r, a0 - 10, a1 + 20)
            axis.axvspan(a0, a1, color=COLORS["outage"], alpha=0.15, lw=0, zorder=0)
            axis.axhline(0, color="k", lw=0.5)
        k_end = end_index(t, a1)
        ax.plot([t[k_end]], [err[k_end]], "o", color=COLORS["withheld"])
        ax.annotate(
            f"drift {abs(err[k_end]):.2f} m after {a1 - a0:g} s", (t[k_end], err[k_end]),
            xytext=(10, 10), textcoords="offset points", color=COLORS["withheld"],
        )  # fmt: skip
        scored = (r.summary.get("outages") or [{}])[0]
        start = scored.get("start_s")
        when = f"first fix + {start:g} s" if start is not None else f"{a0:.1f} s"
        ax.set_title(f"Fig. 4 — GNSS outage at {when}, {a1 - a0:g} s")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("position error [m]")
        ax.legend(loc="upper left", fontsize=8)
        zsel = (t >= a1 - 2) & (t <= a1 + 6)
        zoom.set_xlim(a1 - 2, a1 + 6)
        lim = np.nanmax(np.abs(err[zsel]) + Z95 * sd[zsel]) if zsel.any() else 1.0
        zoom.set_ylim(-1.1 * lim, 1.1 * lim)
        zoom.set_title("recovery (enlarged)")
        zoom.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(r: RunFiles, out_dir: str | Path) -> list[Path]:
    """Write the paper's four figures of the 1-D run ``r`` into ``out_dir``; their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in FIGURES]
    for fn, p in zip((fig1_posterior, fig2_states, fig3_position, fig4_outage), paths, strict=True):
        fn(r, p)
    return paths


def draw_run(run_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """A finished run's figures from its files in ``run_dir``, whichever the model: the
    paper's four for the along-track model, the track, errors and sensor errors for the
    strapdown model, into ``out_dir``. Returns their paths."""
    r = RunFiles(Path(run_dir))
    if r.model == "along-track":
        return write_figures(r, out_dir)
    from pfnav.report.figures3d import draw_strapdown

    return draw_strapdown(r, out_dir)


def filter_label(filt: str, particles: int) -> str:
    """A filter's name in tables and legends: the particle filters with their N."""
    return f"{filt} N={particles}" if filt in ("pf", "rbpf") else filt


def _groups(cols: dict) -> dict[str, list[int]]:
    groups: dict[str, list[int]] = {}
    for i, (f, n) in enumerate(zip(cols["filter"], cols["particles"], strict=True)):
        groups.setdefault(filter_label(f, n), []).append(i)
    return groups


def rmse_over_time(cols: dict, bound: dict, path: Path, scenario: str) -> None:
    """Each filter's position RMSE over the runs, against time, with the PCRLB."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for name, idx in _groups(cols).items():
        t = np.asarray(cols["t"][idx[0]])
        e = np.array([cols["err_position_m"][i] for i in idx])
        ax.plot(t, np.sqrt(np.mean(e**2, axis=0)), lw=1.1, label=f"{name} ({len(idx)} runs)")
    ax.plot(bound["t"], bound["pcrlb_position_m"], "k--", lw=1.5, label="PCRLB")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position RMSE [m]")
    ax.set_title(f"RMSE over time against the posterior Cramér–Rao bound — {scenario}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def drift_distribution(cols: dict, path: Path, scenario: str) -> None:
    """The distribution over runs of each filter's drift at the outage's end."""
    groups = _groups(cols)
    fig, ax = plt.subplots(figsize=(1.6 * len(groups) + 2, 4.5))
    data = [np.asarray(cols["drift_m"], dtype=float)[idx] for idx in groups.values()]
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(range(1, len(groups) + 1), list(groups), rotation=20)
    ax.set_ylabel("drift at the outage's end [m]")
    ax.set_title(f"Outage drift per filter — {scenario}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def allan_figure(fits: dict[str, list], path: Path, title: str) -> None:
    """Log–log Allan deviation of each axis (``fits``: sensor name → per-axis
    :class:`pfnav.sensors.allan.AllanFit`, the gyro's in rad/s shown in °/s), the fitted
    three-term model, and the white-noise (slope −½), floor and random-walk (+½) lines."""
    fig, axes = plt.subplots(1, len(fits), figsize=(6.0 * len(fits), 4.8), squeeze=False)
    for ax, (name, per_axis) in zip(axes[0], fits.items(), strict=True):
        k = np.degrees(1.0) if name == "gyro" else 1.0
        unit = "°/s" if name == "gyro" else "m/s²"
        for label, f in zip("xyz", per_axis, strict=False):
            (line,) = ax.loglog(f.tau_s, k * f.adev, ".", ms=4, label=f"{label} measured")
            tt = np.logspace(np.log10(f.tau_s[0]), np.log10(f.tau_s[-1]), 100)
            ax.loglog(tt, k * f.model(tt), "-", color=line.get_color(), lw=1, label=f"{label} fit")
            ax.loglog(tt, k * f.white / np.sqrt(tt), ":", color=line.get_color(), lw=0.8)
            if f.rate_random_walk > 0:
                ax.loglog(
                    tt,
                    k * f.rate_random_walk * np.sqrt(tt / 3),
                    "--",
                    color=line.get_color(),
                    lw=0.8,
                )
            if f.bias_instability > 0:
                ax.axhline(k * 0.664 * f.bias_instability, color=line.get_color(), lw=0.6, ls="-.")
        ax.set_xlabel("cluster time τ [s]")
        ax.set_ylabel(f"Allan deviation [{unit}]")
        ax.set_title(f"{name}: slope −½ white noise, flat floor, +½ rate random walk", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
