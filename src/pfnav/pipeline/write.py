"""The write stage, the same for both models: ``solution.csv`` and ``solution.parquet``
(the solution's columns), and where the solution is on the map ``solution.pos`` (RTKLIB),
``track.geojson`` and ``track.kml`` (the fixes, the solution, the outages), and
``summary.json``. The figures are the report's (:mod:`pfnav.report`); a run hands them its
solution."""

from __future__ import annotations

from pathlib import Path

from pfnav.io.tables import write_csv, write_json
from pfnav.io.writers import (
    track_layers,
    write_geojson,
    write_kml,
    write_parquet,
    write_rtklib_pos,
)
from pfnav.pipeline.types import Solution


def write_solution(sol: Solution, out_dir: str | Path) -> Path:
    """Write the solution's files into ``out_dir`` (made if missing); returns it."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "solution.csv", sol.columns)
    write_parquet(out / "solution.parquet", sol.columns)
    g = sol.track
    if g is not None:
        write_rtklib_pos(
            out / "solution.pos",
            g.t_gpst,
            g.lat_deg,
            g.lon_deg,
            g.h_m,
            g.std_enu_m,
            vel_enu_mps=g.vel_enu_mps,
            vel_std_enu_mps=g.vel_std_enu_mps,
            **({"mode": g.mode} if g.mode else {}),
        )
        layers = track_layers(
            g.fix_lat_deg, g.fix_lon_deg, g.t_gpst, g.lat_deg, g.lon_deg, g.windows_gpst
        )
        write_geojson(out / "track.geojson", layers)
        write_kml(out / "track.kml", layers)
    write_json(out / "summary.json", sol.summary)
    return out
