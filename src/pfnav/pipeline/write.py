"""The write stage, the same for both models: ``solution.csv`` and ``solution.parquet``
(the solution's columns, with its error against the truth when there is one), ``fixes.csv``
(the fixes offered, and which were used), and where the solution is on the map
``solution.pos`` (RTKLIB), ``track.geojson`` and ``track.kml`` (the fixes, the solution,
the outages), and ``summary.json``. The figures are the report's (:mod:`pfnav.report`); a
run hands them its solution. Every file goes through the run's
:class:`~pfnav.io.outdir.OutputDir`, so that pfnav replaces or removes only its own files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pfnav.io.outdir import OutputDir
from pfnav.io.tables import write_csv, write_json
from pfnav.io.writers import (
    track_layers,
    write_geojson,
    write_kml,
    write_parquet,
    write_rtklib_pos,
)
from pfnav.pipeline.types import Solution


def _write_table(sol: Solution, out: OutputDir, stem: str) -> None:
    cols = dict(sol.columns)
    if sol.error is not None:
        # against the truth: along the track [m, signed] or horizontal [m], as the summary's
        # position_error says
        cols["error_position_m"] = sol.error
        if sol.error_std is not None:
            cols["error_position_std_m"] = sol.error_std
    out.write_with(f"{stem}.csv", lambda p: write_csv(p, cols))
    out.write_with(f"{stem}.parquet", lambda p: write_parquet(p, cols))
    g = sol.track
    if g is not None:
        out.write_with(
            f"{stem}.pos",
            lambda p: write_rtklib_pos(
                p,
                g.t_gpst,
                g.lat_deg,
                g.lon_deg,
                g.h_m,
                g.std_enu_m,
                vel_enu_mps=g.vel_enu_mps,
                vel_std_enu_mps=g.vel_std_enu_mps,
                **({"mode": g.mode} if g.mode else {}),
            ),
        )


# the figures a run draws into its folder's figures/ (pfnav.report.figures and figures3d
# draw them under these names): named here, where the run's outputs are planned, so that
# planning a run does not import the drawing
FIGURES = ("fig1_posterior.png", "fig2_states.png", "fig3_position.png", "fig4_outage.png")
FIGURES_3D = ("track.png", "errors.png", "biases.png")
# the 1-D filter's posterior of the position at its snapshot times (the paper's Fig. 1)
POSTERIOR = "posterior.npz"


def _figure_names() -> tuple[str, ...]:
    return tuple(f"figures/{n}" for n in FIGURES + FIGURES_3D)


def _write_posterior(path: Path, res) -> None:
    """The snapshots' posterior of the along-track position: per snapshot time ``t[i]`` [s]
    the particles' positions ``d_i`` [m] and weights ``w_i``, or a Gaussian mixture's
    weights, means and σ ``w_i, mu_i, sd_i`` [m]."""
    arrays: dict[str, np.ndarray] = {}
    snaps = sorted({**res.snapshots, **res.snapshot_mixtures})
    for i, ts in enumerate(snaps):
        if ts in res.snapshot_mixtures:  # a mixture where there are both (the RBPF's)
            arrays[f"w_{i}"], arrays[f"mu_{i}"], arrays[f"sd_{i}"] = map(
                np.asarray, res.snapshot_mixtures[ts]
            )
        else:
            xs, w = res.snapshots[ts]
            arrays[f"d_{i}"], arrays[f"w_{i}"] = np.asarray(xs)[:, 0], np.asarray(w)
    with open(path, "wb") as fh:
        np.savez_compressed(fh, t=np.asarray(snaps, float), **arrays)


def run_outputs(smooth: bool = True, figures: bool = True, report: bool = True) -> list[str]:
    """The files a run may write (relative to its folder), with these options: the model is
    chosen only once the log is read, so both models' track files and figures are in. With
    every option on, the run's whole family: what a later run removes if it does not write it
    (so that an earlier run's smoothed solution, figures or report never pass for its own)."""
    names = ["solution.csv", "solution.parquet", "solution.pos", "summary.json", "fixes.csv",
             "track.geojson", "track.kml", POSTERIOR]  # fmt: skip
    if smooth:
        names += ["solution_smoothed.csv", "solution_smoothed.parquet", "solution_smoothed.pos"]
    if figures:
        names += list(_figure_names())
    if report:
        names.append("report.html")
    return names


def write_solution(sol: Solution, out: OutputDir) -> Path:
    """Write the solution's files through ``out`` (planned before the run with
    :func:`run_outputs`); returns the folder. A smoothed solution goes beside the forward one
    (``solution_smoothed.*``, the same columns) and into the track files as a layer of its
    own."""
    _write_table(sol, out, "solution")
    if sol.smoothed is not None:
        _write_table(sol.smoothed, out, "solution_smoothed")
    g = sol.track
    if g is not None:
        layers = track_layers(
            g.fix_lat_deg, g.fix_lon_deg, g.t_gpst, g.lat_deg, g.lon_deg, g.windows_gpst
        )
        if sol.smoothed is not None and sol.smoothed.track is not None:
            s = sol.smoothed.track
            layers.append(
                {
                    "name": "smoothed track",
                    "kind": "line",
                    "coords": np.stack([s.lon_deg[::10], s.lat_deg[::10]], axis=1),
                }
            )
        out.write_with("track.geojson", lambda p: write_geojson(p, layers))
        out.write_with("track.kml", lambda p: write_kml(p, layers))
    if sol.model == "along-track":
        res = sol.result.result
        if res.snapshots or res.snapshot_mixtures:
            out.write_with(POSTERIOR, lambda p: _write_posterior(p, res))
    if "fixes" in sol.extra:
        # the fixes the filter was offered, on the run clock, and which it was given
        out.write_with("fixes.csv", lambda p: write_csv(p, sol.extra["fixes"]))
    out.write_with("summary.json", lambda p: write_json(p, sol.summary))
    return out.root
