"""The write stage, the same for both models: ``solution.csv`` and ``solution.parquet``
(the solution's columns, with its error against the truth when there is one), ``fixes.csv``
(the fixes offered, and which were used), and where the solution is on the map
``solution.pos`` (RTKLIB), ``track.geojson`` and ``track.kml`` (the fixes, the solution,
the outages), and ``summary.json``. The figures are the report's (:mod:`pfnav.report`); a
run hands them its solution."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pfnav.io.tables import write_csv, write_json
from pfnav.io.writers import (
    track_layers,
    write_geojson,
    write_kml,
    write_parquet,
    write_rtklib_pos,
)
from pfnav.pipeline.types import Solution


def _write_table(sol: Solution, out: Path, stem: str) -> None:
    cols = dict(sol.columns)
    if sol.error is not None:
        # against the truth: along the track [m, signed] or horizontal [m], as the summary's
        # position_error says
        cols["error_position_m"] = sol.error
    write_csv(out / f"{stem}.csv", cols)
    write_parquet(out / f"{stem}.parquet", cols)
    g = sol.track
    if g is not None:
        write_rtklib_pos(
            out / f"{stem}.pos",
            g.t_gpst,
            g.lat_deg,
            g.lon_deg,
            g.h_m,
            g.std_enu_m,
            vel_enu_mps=g.vel_enu_mps,
            vel_std_enu_mps=g.vel_std_enu_mps,
            **({"mode": g.mode} if g.mode else {}),
        )


# what a run may write: removed before it writes, so that nothing an earlier run left in the
# same folder (its smoothed solution, its figures, its report) passes for this run's
RUN_FILES = (
    "solution_smoothed.csv", "solution_smoothed.parquet", "solution_smoothed.pos",
    "solution.pos", "track.geojson", "track.kml", "fixes.csv", "report.html",
)  # fmt: skip


def _remove_stale(out: Path, inputs: tuple) -> None:
    """pfnav's own files in ``out``, but never one of the run's ``inputs``."""
    from pfnav.report.figures import FIGURES
    from pfnav.report.figures3d import FIGURES_3D

    keep = {Path(f).resolve() for f in inputs if f is not None}
    paths = [out / n for n in RUN_FILES] + [out / "figures" / n for n in FIGURES + FIGURES_3D]
    for path in paths:
        if path.resolve() not in keep:
            path.unlink(missing_ok=True)


def write_solution(sol: Solution, out_dir: str | Path, inputs: tuple = ()) -> Path:
    """Write the solution's files into ``out_dir`` (made if missing; what an earlier run left
    there of pfnav's own files is removed first, never one of the run's ``inputs``); returns
    it. A smoothed
    solution goes beside the forward one (``solution_smoothed.*``, the same columns) and into
    the track files as a layer of its own."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _remove_stale(out, inputs)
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
        write_geojson(out / "track.geojson", layers)
        write_kml(out / "track.kml", layers)
    if "fixes" in sol.extra:
        # the fixes the filter was offered, on the run clock, and which it was given
        write_csv(out / "fixes.csv", sol.extra["fixes"])
    write_json(out / "summary.json", sol.summary)
    return out
