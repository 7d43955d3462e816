"""A finished run's files read back (``summary.json``, ``solution.parquet`` or ``.csv``,
``solution_smoothed.*``, ``fixes.csv``, ``posterior.npz``), for the report page
(:mod:`pfnav.report.html`) and the figures (:mod:`pfnav.report.figures`,
:mod:`pfnav.report.figures3d`): both draw what the run wrote, never the run's objects, so
``pfnav report RUN_DIR`` draws what ``pfnav run --report`` did."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pfnav.evaluate.outages import FIX_USED, FIX_WITHHELD
from pfnav.io.tables import InputError
from pfnav.pipeline.write import POSTERIOR


def read_table(path: Path) -> dict[str, np.ndarray] | None:
    """A solution table written by the run (Parquet, else CSV); None when the run has none."""
    import pyarrow as pa
    import pyarrow.parquet as pa_pq

    pq, csv = path.with_suffix(".parquet"), path.with_suffix(".csv")
    try:
        if pq.exists():
            t = pa_pq.read_table(pq)
            return {c: t.column(c).to_numpy() for c in t.column_names}
        if csv.exists():
            with csv.open() as fh:
                names = fh.readline().strip().split(",")
            data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
            return {n: data[:, j] for j, n in enumerate(names)}
    except (pa.ArrowException, OSError, ValueError, UnicodeDecodeError) as e:
        where = pq if pq.exists() else csv
        raise InputError(f"{where}: not a table pfnav wrote ({str(e).splitlines()[0]})") from None
    return None


def status_of(fixes: dict) -> np.ndarray:
    """fixes.csv's status per fix (:func:`pfnav.evaluate.outages.fix_status`)."""
    if "status" in fixes:
        return fixes["status"].astype(int)
    return np.where(fixes["used"] > 0, FIX_USED, FIX_WITHHELD)  # a run before the codes


def plane(cols: dict, origin: tuple[float, float, float] | None) -> tuple[np.ndarray, ...] | None:
    """East and north [m] of a table's samples: its own ``e``/``n`` (3-D), or its lat/lon put
    about ``origin`` (the 1-D solution on the fixes' track); None without a map position."""
    if "e" in cols and "n" in cols:
        return cols["e"], cols["n"]
    if "lat" in cols and origin is not None:
        import pymap3d

        h = cols.get("h", np.full(cols["lat"].shape, origin[2]))
        e, n, _ = pymap3d.geodetic2enu(cols["lat"], cols["lon"], h, *origin)
        return np.asarray(e), np.asarray(n)
    return None


class RunFiles:
    """A finished run's files, read once."""

    def __init__(self, run_dir: Path):
        self.dir = run_dir
        p = run_dir / "summary.json"
        if not p.is_file():
            raise InputError(f"{run_dir}: no summary.json here (not the --out folder of a run)")
        try:
            self.summary = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(f"{p}: not a summary written by pfnav ({e})") from None
        self.sol = read_table(run_dir / "solution")
        if self.sol is None:
            raise InputError(f"{run_dir}: no solution.parquet or solution.csv here")
        self.smoothed = read_table(run_dir / "solution_smoothed")
        self.fixes = read_table(run_dir / "fixes")
        self.model = self.summary.get("model", "along-track")
        self.kind = self.summary.get("position_error", "along-track")
        self.windows = self._windows()
        origin = None
        if self.fixes is not None and "lat" in self.fixes:
            f = self.fixes
            origin = (float(f["lat"][0]), float(f["lon"][0]), float(f.get("h", [0.0])[0]))
        elif "lat" in self.sol:
            origin = (float(self.sol["lat"][0]), float(self.sol["lon"][0]), 0.0)
        self.origin = origin

    def posterior(self) -> dict[float, tuple]:
        """The 1-D filter's posterior of the position at its snapshot times [s] (``[filter]
        snapshots_s``): ``("particles", d, w)`` — each particle's along-track position [m]
        and normalised weight — or ``("mixture", w, mu, sd)`` for a Kalman filter or the
        RBPF's Gaussians; empty when the run wrote none."""
        p = self.dir / POSTERIOR
        if not p.is_file():
            return {}
        out: dict[float, tuple] = {}
        with np.load(p) as z:
            for i, ts in enumerate(z["t"]):
                if f"d_{i}" in z:
                    out[float(ts)] = ("particles", z[f"d_{i}"], z[f"w_{i}"])
                else:
                    out[float(ts)] = ("mixture", z[f"w_{i}"], z[f"mu_{i}"], z[f"sd_{i}"])
        return out

    def truth_states(self) -> dict[str, np.ndarray] | None:
        """The truth's own states (``t`` and any of ``d, v, a, b, S``) where the truth the
        run was scored against is one of pfnav's along-track CSVs (a simulated drive's);
        None for any other truth (a real log's track has no accelerometer bias)."""
        from pfnav.io.tables import read_table as read_csv

        path = (self.summary.get("inputs") or {}).get("truth")
        if not path or not Path(path).is_file():
            return None
        try:
            tab = read_csv(Path(path), ("t",), optional=("d", "v", "a", "b", "S"))
        except InputError:
            return None  # a .pos or NMEA truth: not a table of states
        return {c: tab[c] for c in ("t", "d", "v", "a", "b", "S") if c in tab.columns}

    def _windows(self) -> list[tuple[float, float]]:
        """The outage windows on the run clock [s], as the run recorded them; a run written
        before that record existed has them from its scores, placed from the first fix in
        fixes.csv (or t = 0 without it)."""
        if "outage_windows_s" in self.summary:
            return [(float(a), float(b)) for a, b in self.summary["outage_windows_s"]]
        outs = self.summary.get("outages") or []
        t_first = float(self.fixes["t"][0]) if self.fixes is not None else 0.0
        return [(t_first + o["start_s"], t_first + o["start_s"] + o["length_s"]) for o in outs]
