"""The paper's four figures, drawn from a run (with truth where the run had it)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pfnav.evaluate.metrics import truth_at  # noqa: E402
from pfnav.evaluate.outages import end_index  # noqa: E402
from pfnav.pipeline.score import Z95  # noqa: E402

if TYPE_CHECKING:
    from pfnav.pipeline.types import FusionRun, Solution

from pfnav.pipeline.write import FIGURES  # noqa: E402  (the run's outputs are named there)


def _shade_outages(ax, run: FusionRun) -> None:
    for i, o in enumerate(run.outages):
        a, b = o.window(float(run.gnss_t[0]))
        ax.axvspan(a, b, color="0.85", zorder=0, label="GNSS outage" if i == 0 else None)


def fig1_posterior(run: FusionRun, path: Path) -> None:
    """Posterior of position at the snapshot times: a weighted histogram of the particles, or
    the Gaussian (mixture) density of a Kalman filter or RBPF."""
    res = run.result
    snaps = {**{t: ("particles", v) for t, v in res.snapshots.items()}}
    snaps.update({t: ("mixture", v) for t, v in res.snapshot_mixtures.items()})
    n = max(len(snaps), 1)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), squeeze=False)
    for ax, (ts, (kind, val)) in zip(axes[0], sorted(snaps.items()), strict=False):
        if kind == "particles":
            xs, w = val
            d = xs[:, 0]
            mean = float(np.sum(w * d))
            bins = max(10, min(60, int(np.sqrt(d.size)) * 2))
            ax.hist(d - mean, bins=bins, weights=w, density=True, color="tab:blue", alpha=0.7)
            ax.set_title(f"t = {ts:g} s, N = {d.size}")
        else:
            w, mu, sd = val
            mean = float(np.sum(w * mu))
            spread = np.sqrt(np.sum(w * (sd**2 + (mu - mean) ** 2)))
            xg = np.linspace(-4 * spread, 4 * spread, 400)
            dens = np.zeros_like(xg)
            for wi, mi, si in zip(w, mu, sd, strict=True):
                if si > 0:
                    dens += (
                        wi * np.exp(-0.5 * ((xg + mean - mi) / si) ** 2) / (si * np.sqrt(2 * np.pi))
                    )
            ax.fill_between(xg, dens, color="tab:blue", alpha=0.5)
            ax.set_title(f"t = {ts:g} s, {w.size} Gaussian(s)")
        ax.set_xlabel("position − posterior mean [m]")
        if run.truth is not None:
            dt = float(truth_at(np.array([ts]), run.truth["t"], run.truth["d"])[0])
            ax.axvline(dt - mean, color="k", ls="--", label="truth")
            ax.legend(loc="upper right", fontsize=8)
    axes[0][0].set_ylabel("posterior density [1/m]")
    if not snaps:
        axes[0][0].text(0.5, 0.5, "no snapshot times inside the data", ha="center")
    fig.suptitle("Fig. 1 — posterior of the along-track position")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig2_states(run: FusionRun, path: Path) -> None:
    """Acceleration, bias and scale-factor estimates with 95 % band (±1.96σ) against truth."""
    res = run.result
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    spec = [(2, "a", "acceleration [m/s²]", 1.0), (3, "b", "bias [m/s²]", 1.0)]
    spec.append((4, "S", "scale-factor error [%]", 100.0))
    for ax, (j, name, label, scale) in zip(axes, spec, strict=True):
        m, s = res.mean[:, j] * scale, res.std[:, j] * scale
        ax.fill_between(
            res.t, m - Z95 * s, m + Z95 * s, color="tab:blue", alpha=0.25, label="95 % (±1.96σ)"
        )
        ax.plot(res.t, m, color="tab:blue", lw=1, label=f"{run.summary['filter']} estimate")
        if run.truth is not None and name in run.truth:
            ax.plot(run.truth["t"], run.truth[name] * scale, "k--", lw=1, label="truth")
        _shade_outages(ax, run)
        ax.set_ylabel(label)
    axes[0].legend(loc="upper right", fontsize=8, ncol=4)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Fig. 2 — IMU states estimated ({run.summary['filter']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_smoothed(ax, run: FusionRun, sel: np.ndarray | None = None) -> None:
    """The smoothed error and its 95 % band (±1.96σ), where the run has a smoother and a truth."""
    sm = run.smoothed
    if sm is None or run.truth is None:
        return
    sel = np.ones(sm.t.size, bool) if sel is None else sel
    pos, sd = run.position(sm)
    err = pos - truth_at(sm.t, run.truth["t"], run.truth["d"])
    t, e, s = sm.t[sel], err[sel], sd[sel]
    ax.fill_between(
        t, e - Z95 * s, e + Z95 * s, color="tab:green", alpha=0.15, label="smoothed 95 % (±1.96σ)"
    )
    ax.plot(t, e, color="tab:green", lw=1.0, label="smoothed")


def fig3_position(run: FusionRun, path: Path) -> None:
    """Position error of the fused estimate and of GNSS alone (or position, without truth)."""
    res = run.result
    fig, ax = plt.subplots(figsize=(8, 4))
    if run.truth is not None:
        pos, sd = run.position()
        err = pos - truth_at(res.t, run.truth["t"], run.truth["d"])
        g_err = run.gnss_d - run.truth_gnss_d
        k = run.gnss_kept
        ax.plot(run.gnss_t[k], g_err[k], ".", ms=2, color="tab:orange", label="GNSS alone")
        if (~k).any():
            ax.plot(run.gnss_t[~k], g_err[~k], ".", ms=2, color="0.6", label="GNSS withheld")
        ax.plot(res.t, err, color="tab:blue", lw=1.2, label=f"{run.summary['filter']} fused")
        ax.fill_between(
            res.t,
            -Z95 * sd,
            Z95 * sd,
            color="tab:blue",
            alpha=0.15,
            label="95 % (±1.96σ)",
        )
        _plot_smoothed(ax, run)
        ax.set_ylabel("position error [m]")
    else:
        ax.plot(run.gnss_t, run.gnss_d, ".", ms=2, color="tab:orange", label="GNSS")
        ax.plot(res.t, res.mean[:, 0], color="tab:blue", lw=1.2, label="fused")
        ax.set_ylabel("along-track position [m]")
    _shade_outages(ax, run)
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Fig. 3 — along-track position")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig4_outage(run: FusionRun, path: Path) -> None:
    """The first outage: error through it, its drift marked, and an enlarged recovery."""
    res = run.result
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(10, 4), gridspec_kw={"width_ratios": [2, 1]})
    if not run.outages or run.truth is None:
        msg = "no outage" if not run.outages else "no truth to score against"
        for a in (ax, zoom):
            a.text(0.5, 0.5, msg, ha="center", va="center", transform=a.transAxes)
    else:
        o = run.outages[0]
        a0, a1 = o.window(float(run.gnss_t[0]))
        pos, sd = run.position()
        err = pos - truth_at(res.t, run.truth["t"], run.truth["d"])
        sel = (res.t >= a0 - 10) & (res.t <= a1 + 20)
        for axis in (ax, zoom):
            axis.fill_between(
                res.t[sel],
                err[sel] - Z95 * sd[sel],
                err[sel] + Z95 * sd[sel],
                color="tab:blue",
                alpha=0.2,
                label="95 % (±1.96σ)",
            )
            axis.plot(res.t[sel], err[sel], color="tab:blue", label="error")
            _plot_smoothed(axis, run, sel)
            axis.axvspan(a0, a1, color="0.85", zorder=0)
            axis.axhline(0, color="k", lw=0.5)
        k_end = end_index(res.t, a1)
        drift = abs(err[k_end])
        ax.plot([res.t[k_end]], [err[k_end]], "o", color="tab:red")
        ax.annotate(
            f"drift {drift:.2f} m after {o.length_s:g} s",
            (res.t[k_end], err[k_end]),
            xytext=(10, 10),
            textcoords="offset points",
            color="tab:red",
        )
        ax.set_title(f"Fig. 4 — GNSS outage {o.start_s:g}–{o.start_s + o.length_s:g} s")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("position error [m]")
        ax.legend(loc="upper left", fontsize=8)
        zsel = (res.t >= a1 - 2) & (res.t <= a1 + 6)
        zoom.set_xlim(a1 - 2, a1 + 6)
        lim = np.nanmax(np.abs(err[zsel]) + Z95 * sd[zsel]) if zsel.any() else 1.0
        zoom.set_ylim(-1.1 * lim, 1.1 * lim)
        zoom.set_title("recovery (enlarged)")
        zoom.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(run: FusionRun, out_dir: str | Path) -> list[Path]:
    """Write the four figures into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / name for name in FIGURES]
    for fn, p in zip((fig1_posterior, fig2_states, fig3_position, fig4_outage), paths, strict=True):
        fn(run, p)
    return paths


def draw_solution(sol: Solution, out_dir: str | Path) -> list[Path]:
    """A run's figures, whichever the model: the paper's four for the along-track model, the
    track, errors and sensor errors for the strapdown model. Returns their paths."""
    if sol.model == "along-track":
        return write_figures(sol.result, out_dir)
    from pfnav.report.figures3d import draw_strapdown

    return draw_strapdown(sol, out_dir)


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
