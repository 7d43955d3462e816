"""Sensor grades × trajectories × seeds through the files: #23's bars on simulated logs.

For each grade (consumer, industrial, tactical: :mod:`pfnav.sim.grades`), trajectory
(highway, city, walk) and seed: ``pfnav simulate --grade G --trajectory T --seed S`` writes
the logs and their config (the lever arm alone), then ``pfnav run`` with the **default**
filter of each model that applies — the 3-D for all, the 1-D along-track for the cars
(``--models`` adds the 3-D RBPF) — with two 15 s outages and ``--smooth``. Per cell it
prints the mean (and worst seed) of

- ``cov``: ``coverage_95_position`` forward (bar [0.90, 0.99]),
- ``covS``: the smoothed one (bar [0.85, 0.99]),
- ``NEES``: the mean horizontal NEES per degree of freedom after the start — the north-east
  error against the solution's e/n σ and ``cov_ne`` (3-D), the summary's ``nees_position`` (1-D);
  bar [0.5, 2],
- ``fix/gnss``: ``rmse_position_at_fixes_m`` / ``rmse_gnss_only_m`` (bar ≤ 1; 3-D ≤ 0.8),
- ``drift``: the median of the outages' ``drift_m`` [m],

and flags a cell whose mean misses a bar (COV, COVS, NEES, FIX) and how many seeds missed
it. Usage::

    python benchmarks/grades.py [--seeds 10] [--grades consumer,industrial,tactical]
        [--trajectories highway,city,walk] [--workers 2] [--models 3d,1d[,rbpf]] [--duration 180]
        [--gnss-sigma-factor 1] [--gnss-velocity ned|speed-course] [--work DIR]

The commands it ran are printed first, the wall time last.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # this checkout's pfnav, not an installed one
BARS = {"cov": (0.90, 0.99), "covS": (0.85, 0.99), "nees": (0.5, 2.0)}
FIX_BAR = {"3d": 0.8, "rbpf": 0.8, "1d": 1.0}


def pfnav_cmd() -> list[str]:
    """``pfnav`` of this checkout: the interpreter running this script, its src first."""
    return [sys.executable, "-c", "import sys; from pfnav.cli import app; sys.exit(app())"]


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT / "src") + os.pathsep + e.get("PYTHONPATH", "")
    return e


def nees_per_dof(run: Path, truth: Path, model: str) -> float:
    """The mean horizontal NEES per degree of freedom of a run against the truth."""
    if model == "1d":  # the position scored against its σ, as pfnav run's summary has it
        return float(json.loads((run / "summary.json").read_text())["nees_position"])
    sol = np.genfromtxt(run / "solution.csv", delimiter=",", names=True)
    from pfnav.io.rtklib import read_rtklib_pos
    from pfnav.pipeline.score import _error_ne

    tr = read_rtklib_pos(truth)
    tg = sol["t_gpst"]
    lat = np.interp(tg, tr.t, np.radians(tr.lat_deg), left=np.nan, right=np.nan)
    lon = np.interp(tg, tr.t, np.radians(tr.lon_deg), left=np.nan, right=np.nan)
    llh = np.column_stack([np.radians(sol["lat"]), np.radians(sol["lon"]), sol["h"]])
    ne = _error_ne(llh, lat, lon)
    vn, ve, c = sol["n_std"] ** 2, sol["e_std"] ** 2, sol["cov_ne"]
    det = vn * ve - c**2
    nees = (ve * ne[:, 0] ** 2 - 2 * c * ne[:, 0] * ne[:, 1] + vn * ne[:, 1] ** 2) / det / 2.0
    ok = np.isfinite(nees) & np.isfinite(sol["error_position_m"])
    return float(np.mean(nees[ok]))


def one_case(grade: str, traj: str, seed: int, args, work: Path, log: list[str]) -> list[dict]:
    """Simulate one case and run each model on it; one row of scores per model."""
    from pfnav.sim.grades import TRAJECTORIES

    case = work / f"{grade}-{traj}-{seed}"
    sim = case / "sim"
    cmds = [
        [
            "simulate",
            "--grade", grade,
            "--trajectory", traj,
            "--seed", str(seed),
            "--duration", f"{args.duration:g}",
            "--gnss-sigma-factor", f"{args.gnss_sigma_factor:g}",
            "--gnss-velocity", args.gnss_velocity,
            "--out", str(sim),
        ]
    ]  # fmt: skip
    models = [m for m in args.models.split(",") if m != "1d" or TRAJECTORIES[traj]["one_d"]]
    outages = []
    for start in args.outages:
        outages += ["--outage", f"{start:g}:15"]
    for m in models:
        cmds.append(
            [
                "run",
                "--config", str(sim / "config.toml"),
                "--imu", str(sim / "imu.csv"),
                "--gnss", str(sim / "gnss.pos"),
                "--truth", str(sim / "truth.pos"),
                "--model", "along-track" if m == "1d" else "strapdown",
                *(["--filter", "rbpf"] if m == "rbpf" else []),
                *(["--seed", str(seed)] if m != "3d" else []),
                *outages,
                "--smooth", "--quiet", "--no-figures",
                "--out", str(case / m),
            ]
        )  # fmt: skip
    rows = []
    for c in cmds:
        log.append("pfnav " + shlex.join(c))
        r = subprocess.run(pfnav_cmd() + c, env=env(), capture_output=True, text=True)
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or ["?"])[-1]
            rows.append({"grade": grade, "traj": traj, "seed": seed, "failed": last})
            return rows
    for m in models:
        s = json.loads((case / m / "summary.json").read_text())
        drifts = [o["drift_m"] for o in s.get("outages", []) if o.get("drift_m") is not None]
        fix, gnss = s.get("rmse_position_at_fixes_m"), s.get("rmse_gnss_only_m")
        rows.append(
            {
                "grade": grade,
                "traj": traj,
                "model": m,
                "seed": seed,
                "cov": s.get("coverage_95_position"),
                "covS": (s.get("smoothed") or {}).get("coverage_95_position"),
                "nees": nees_per_dof(case / m, sim / "truth.pos", m),
                "fix": fix / gnss if fix is not None and gnss else None,
                "fix_m": fix,
                "gnss_m": gnss,
                "drift": float(np.median(drifts)) if drifts else None,
            }
        )
    return rows


def _fmt(vals: list, spec: str = ".3f", worst=None) -> str:
    v = [x for x in vals if x is not None and math.isfinite(x)]
    if not v:
        return "—"
    w = worst(v) if worst else None
    return f"{np.mean(v):{spec}}" + (f" ({w:{spec}})" if w is not None else "")


def _far(lo: float, hi: float):
    """The value of a list farthest outside [lo, hi] (the worst seed)."""
    return lambda vals: max(vals, key=lambda x: max(lo - x, x - hi))


def table(rows: list[dict]) -> str:
    cells: dict[tuple, list[dict]] = {}
    for r in rows:
        if "failed" in r:
            continue
        cells.setdefault((r["grade"], r["traj"], r["model"]), []).append(r)
    head = (
        "| grade | trajectory | model | seeds | cov | covS | NEES | fix/gnss "
        "| fix m / gnss m | drift m | flags |"
    )
    out = [head, "|" + "---|" * 11]
    for (g, t, m), rs in cells.items():
        flags = []
        for key, (lo, hi) in BARS.items():
            v = [r[key] for r in rs if r[key] is not None]
            miss = sum(1 for x in v if not lo <= x <= hi)
            if v and not lo <= np.mean(v) <= hi:
                flags.append(f"{key.upper()}({miss}/{len(v)})")
            elif miss:
                flags.append(f"{key.lower()}:{miss}/{len(v)}")
        v = [r["fix"] for r in rs if r["fix"] is not None]
        miss = sum(1 for x in v if x > FIX_BAR[m])
        if v and np.mean(v) > FIX_BAR[m]:
            flags.append(f"FIX({miss}/{len(v)})")
        elif miss:
            flags.append(f"fix:{miss}/{len(v)}")

        out.append(
            f"| {g} | {t} | {m} | {len(rs)} "
            f"| {_fmt([r['cov'] for r in rs], worst=_far(*BARS['cov']))} "
            f"| {_fmt([r['covS'] for r in rs], worst=_far(*BARS['covS']))} "
            f"| {_fmt([r['nees'] for r in rs], '.2f', worst=_far(*BARS['nees']))} "
            f"| {_fmt([r['fix'] for r in rs], '.2f', worst=max)} "
            f"| {_fmt([r['fix_m'] for r in rs], '.2f')} / {_fmt([r['gnss_m'] for r in rs], '.2f')} "
            f"| {_fmt([r['drift'] for r in rs], '.2f', worst=max)} "
            f"| {' '.join(flags)} |"
        )
    failed = [r for r in rows if "failed" in r]
    for r in failed:
        out.append(f"FAILED {r['grade']} {r['traj']} seed {r['seed']}: {r['failed']}")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10, help="seeds 1..N")
    p.add_argument("--grades", default="consumer,industrial,tactical")
    p.add_argument("--trajectories", default="highway,city,walk")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--models",
        default="3d,1d",
        help="3d (the default 3-D filter), 1d (the 1-D default, cars only), rbpf (3-D RBPF)",
    )
    p.add_argument("--duration", type=float, default=180.0, help="each log's length [s]")
    p.add_argument(
        "--outages", type=float, nargs="+", default=[60.0, 120.0], help="starts of 15 s outages [s]"
    )
    p.add_argument("--gnss-sigma-factor", type=float, default=1.0, help="declared / true sigma")
    p.add_argument(
        "--gnss-velocity", default="ned", choices=["ned", "speed-course"], help="receiver velocity"
    )
    p.add_argument("--work", type=Path, default=None, help="keep the runs here (default: temp)")
    a = p.parse_args(argv)
    t0 = time.time()
    tmp = None
    if a.work is None:
        tmp = tempfile.TemporaryDirectory(prefix="pfnav-grades-")
        work = Path(tmp.name)
    else:
        work = a.work
        work.mkdir(parents=True, exist_ok=True)
    cases = [
        (g, t, s)
        for g in a.grades.split(",")
        for t in a.trajectories.split(",")
        for s in range(1, a.seeds + 1)
    ]
    logs: list[list[str]] = [[] for _ in cases]
    with ThreadPoolExecutor(max_workers=max(1, a.workers)) as ex:
        futs = [ex.submit(one_case, *c, a, work, logs[i]) for i, c in enumerate(cases)]
        rows = [r for f in futs for r in f.result()]
    print("# commands run")
    for lg in logs:
        for c in lg:
            print(c)
    print()
    print(table(rows))
    print(f"\n{len(cases)} cases, wall time {time.time() - t0:.0f} s (workers {a.workers})")
    (work / "grades.json").write_text(json.dumps(rows, indent=1))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
