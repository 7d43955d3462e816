"""#24's own-multipath case: walk0827 tightly coupled, the EKF (a Huber gate per satellite)
against the bank (a multipath belief per satellite and navigator), and what each did with
each satellite.

Runs ``pfnav run --coupling tight`` on the walk's u-blox log (``--filter ekf`` and
``--filter rbpf``) scored against the RTK track less its offset, and prints each filter's
horizontal RMSE and 95 % coverage, then per satellite: its median elevation and C/N0, the
RMS of its single-point residuals, the median σ the filter gives its pseudorange (the
elevation and C/N0 model, with the correlation scaling), and each filter's weight on it
over time as a share of its full weight, λ̂σ² (the solution's ``weight_<sat>`` columns: the
mean, the smallest, and the seconds under a half). Usage::

    python benchmarks/walk_multipath.py [--data ../shared/data] [--particles 100] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def run(data: Path, out: Path, *extra: str) -> dict:
    walk = data / "walk0827"
    cmd = [
        sys.executable, "-m", "pfnav.cli", "run", "--config", str(ROOT / "examples/walk0827.toml"),
        "--imu", str(walk / "imu_1730.csv"), "--gnss", str(walk / "gnss_1730.ubx"),
        "--gnss-format", "ubx-raw", "--truth", str(walk / "gnss_1730_sf.pos"),
        "--truth-offset", "estimate", "--model", "strapdown", "--coupling", "tight",
        "--no-figures", "--quiet", "--out", str(out), *extra,
    ]  # fmt: skip
    print(shlex.join(cmd), flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    if r.returncode != 0:
        raise SystemExit(r.stderr.strip().splitlines()[-1])
    return json.loads((out / "summary.json").read_text())


def satellites(data: Path) -> dict:
    """Per satellite: median elevation [deg], C/N0 [dB-Hz], single-point residual RMS [m],
    and the median σ the filter takes for its pseudorange [m] (pfnav.gnss.ranges)."""
    sys.path.insert(0, str(ROOT / "src"))
    from pfnav.gnss.ranges import range_measurements
    from pfnav.gnss.spp import read_raw_gnss

    g = read_raw_gnss(data / "walk0827/gnss_1730.ubx", "ubx-raw")
    rm = range_measurements(g.obs, g.eph, g.sol, g.states)
    res = g.sol.residual_m
    out = {}
    for s in rm.satellites:
        m = rm.satellite == s
        ms = (g.obs.satellite == s) & g.sol.used & np.isfinite(res)
        out[s] = {
            "el": float(np.degrees(np.median(rm.el_rad[m]))),
            "cno": float(np.median(rm.cno_dbhz[m])),
            "resid": float(np.sqrt(np.mean(res[ms] ** 2))) if ms.any() else float("nan"),
            "sigma": float(np.median(np.sqrt(rm.pr_var[m]))),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", default=os.environ.get("PFNAV_DATA", str(ROOT.parent / "shared/data"))
    )
    ap.add_argument("--particles", type=int, default=100)
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    data = Path(a.data)
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-walk-mp-"))
    ekf = run(data, work / "ekf", "--filter", "ekf")
    bank = run(data, work / "rbpf", "--filter", "rbpf", "--particles", str(a.particles))
    print("\nwalk0827 tightly coupled, horizontal (RTK track less its offset):")
    for name, s in (("EKF", ekf), (f"bank of {a.particles}", bank)):
        print(
            f"  {name:12s} RMSE {s['rmse_position_at_fixes_m']:.3f} m, "
            f"coverage {s['coverage_95_position']:.3f}"
        )
    sats = satellites(data)
    print(
        "\nsat    el[deg] C/N0  resid[m] sigma[m] | EKF weight mean  min  s<0.5 "
        "| bank weight mean  min  s<0.5"
    )
    for s, v in sorted(sats.items(), key=lambda kv: -kv[1]["resid"]):
        we, wb = ekf["range_weights"].get(s), bank["range_weights"].get(s)
        cells = []
        for w in (we, wb):
            cells.append(
                "      -      -     -"
                if w is None or w["mean"] is None
                else f"{w['mean']:11.3f} {w['min']:5.3f} {w['seconds_under_half']:5.1f}"
            )
        print(
            f"{s}  {v['el']:6.1f} {v['cno']:5.1f} {v['resid']:8.2f} {v['sigma']:8.2f} |"
            f"     {cells[0]} |      {cells[1]}"
        )


if __name__ == "__main__":
    main()
