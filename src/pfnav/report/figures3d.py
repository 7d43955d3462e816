"""Figures of a 3-D strapdown run: the track with its outages, the errors over time, and the
sensor-error estimates."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pfnav.pipeline.score import radius_95_h  # noqa: E402
from pfnav.pipeline.write import FIGURES_3D  # noqa: E402  (the run's outputs are named there)
from pfnav.report.run_files import RunFiles  # noqa: E402
from pfnav.report.style import AXIS_COLORS, COLORS  # noqa: E402  (the page's, on paper too)

FIXES, FUSED, OUTAGE = COLORS["fixes"], COLORS["fused"], COLORS["outage"]


def _shade(ax, windows: list[tuple[float, float]]) -> None:
    for i, (a, b) in enumerate(windows):
        ax.axvspan(
            a, b, color=OUTAGE, alpha=0.15, lw=0, zorder=0,
            label="GNSS outage" if i == 0 else None,
        )  # fmt: skip


def write_figures_3d(
    out_dir: str | Path,
    t: np.ndarray,
    enu: np.ndarray,
    fix_enu: np.ndarray,
    windows: list[tuple[float, float]],
    err_h: np.ndarray | None,
    bound95_h: np.ndarray,
    bias_acc: np.ndarray,
    bias_acc_std: np.ndarray,
    bias_gyro_dps: np.ndarray,
    bias_gyro_std_dps: np.ndarray,
) -> list[Path]:
    """Draw the three figures into ``out_dir``; times in s of the run clock, ENU in m about
    the first fix, biases in m/s² and deg/s (vehicle FRD); ``bound95_h`` [m] the radius of
    the circle that holds 95 % of the filter's horizontal Gaussian
    (:func:`pfnav.pipeline.score.radius_95_h`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(fix_enu[:, 0], fix_enu[:, 1], ".", ms=2, color=FIXES, label="GNSS fixes")
    ax.plot(enu[:, 0], enu[:, 1], "-", lw=1, color=FUSED, label="fused")
    for i, (a, b) in enumerate(windows):
        m = (t >= a) & (t < b)
        ax.plot(
            enu[m, 0], enu[m, 1], "-", lw=2.5, color=OUTAGE,
            label="fused in the outages" if i == 0 else None,
        )  # fmt: skip
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    ax.set_title("Track: the fixes, the fused solution and the outages")
    paths.append(out / FIGURES_3D[0])
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4))
    _shade(ax, windows)
    if err_h is not None:
        ax.plot(t, err_h, lw=0.8, color=FUSED, label="horizontal error")
    ax.plot(
        t,
        bound95_h,
        lw=0.8,
        ls="--",
        color=FUSED,
        label="95 % bound (circle holding 95 % of the filter's 2-D Gaussian)",
    )
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("[m]")
    ax.legend()
    ax.set_title("Horizontal position error and the filter's own 95 % bound")
    paths.append(out / FIGURES_3D[1])
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, val, sd, unit, name in (
        (axes[0], bias_acc, bias_acc_std, "m/s²", "accelerometer bias"),
        (axes[1], bias_gyro_dps, bias_gyro_std_dps, "deg/s", "gyro bias"),
    ):
        _shade(ax, windows)
        for j, axis in enumerate(("x (forward)", "y (right)", "z (down)")):
            ax.plot(t, val[:, j], lw=0.9, color=AXIS_COLORS[j], label=axis)
            ax.fill_between(
                t, val[:, j] - sd[:, j], val[:, j] + sd[:, j], color=AXIS_COLORS[j], alpha=0.15
            )
        ax.set_ylabel(f"{name} [{unit}]")
        ax.legend(ncol=4, fontsize=8)
    axes[1].set_xlabel("time [s]")
    axes[0].set_title("Sensor-error estimates (±1σ)")
    paths.append(out / FIGURES_3D[2])
    fig.savefig(paths[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return paths


def draw_strapdown(r: RunFiles, out_dir: str | Path) -> list[Path]:
    """The three figures of a finished 3-D run from its files (:func:`write_figures_3d`):
    the solution's track, error, σ and biases, and the fixes it was given."""
    c = r.sol
    cov_ne = c["cov_ne"] if "cov_ne" in c else np.zeros(c["t"].size)
    f = r.fixes
    fed = np.stack([f["e"], f["n"]], axis=1) if f is not None and "e" in f else np.empty((0, 2))
    std = [(c.get(f"ba_{a}_std"), c.get(f"bg_{a}_std_dps")) for a in "xyz"]
    return write_figures_3d(
        out_dir,
        c["t"],
        np.stack([c["e"], c["n"]], axis=1),
        fed,
        r.windows,
        c.get("error_position_m"),
        radius_95_h(c["n_std"] ** 2, c["e_std"] ** 2, cov_ne),
        np.stack([c[f"ba_{a}"] for a in "xyz"], axis=1),
        np.stack([s[0] for s in std], axis=1),
        np.stack([c[f"bg_{a}_dps"] for a in "xyz"], axis=1),
        np.stack([s[1] for s in std], axis=1),
    )
