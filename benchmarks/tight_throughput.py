"""#24's throughput: both tightly coupled filters as real-time factors, on walk0827 and on a
simulated hour.

``pfnav simulate --grade consumer --trajectory city --duration 3600 --raw-nav <walk0827's
.ubx>`` writes an hour's drive with the raw measurements of the walk's satellites (its
ephemerides, moved to the hour around their epoch); each filter runs it with
``pfnav run --coupling tight`` (``--filter ekf``; ``--filter rbpf --particles N``), and the
walk's own log likewise. Prints, per log and filter, the filter's run time and real-time
factor (the summary's ``runtime_s``: reading and writing apart), the whole command's wall
time, every kernel compiled beforehand (a first run of each on the walk), and the
horizontal RMSE and 95 % coverage against the truth (the walk's RTK track less its offset,
the simulated truth). Usage::

    python benchmarks/tight_throughput.py [--data ../shared/data] [--duration 3600]
        [--particles 20 100] [--work DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from _common import DATA, PY, ROOT, sh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=DATA)
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--particles", type=int, nargs="+", default=[20, 100])
    ap.add_argument("--work", default=None)
    a = ap.parse_args()
    walk = Path(a.data) / "walk0827"
    nav = walk / "gnss_1730.ubx"
    work = Path(a.work or tempfile.mkdtemp(prefix="pfnav-tight-"))
    filters = {"EKF": ["--filter", "ekf"]}
    for n in a.particles:
        filters[f"bank of {n}"] = ["--filter", "rbpf", "--particles", str(n)]
    walk_args = ["--config", str(ROOT / "examples/walk0827.toml"), "--imu",
                 str(walk / "imu_1730.csv"), "--gnss", str(nav), "--gnss-format", "ubx-raw",
                 "--truth", str(walk / "gnss_1730_sf.pos"),
                 "--truth-offset", "estimate"]  # fmt: skip
    sim = work / "hour"
    t_sim = sh(PY + ["simulate", "--out", str(sim), "--grade", "consumer", "--trajectory",
                     "city", "--duration", f"{a.duration:g}", "--raw-nav", str(nav)])  # fmt: skip
    sim_args = ["--config", str(sim / "config.toml"), "--imu", str(sim / "imu.csv"), "--gnss",
                str(sim / "gnss.obs"), "--gnss-format", "rinex-obs", "--nav", str(nav),
                "--truth", str(sim / "truth.pos")]  # fmt: skip
    logs = {"walk0827": walk_args, f"simulated {a.duration:g} s": sim_args}
    rows = []
    for extra in filters.values():  # compile each filter's kernels first
        sh(PY + ["run", *walk_args, "--model", "strapdown", "--coupling", "tight", *extra,
                 "--no-figures", "--quiet", "--out", str(work / "warm")])  # fmt: skip
    for log, args in logs.items():
        for name, extra in filters.items():
            out = work / f"{log.split()[0]}_{name.replace(' ', '_')}"
            wall = sh(PY + ["run", *args, "--model", "strapdown", "--coupling", "tight", *extra,
                            "--no-figures", "--quiet", "--out", str(out)])  # fmt: skip
            s = json.loads((out / "summary.json").read_text())
            score = (s.get("rmse_position_at_fixes_m"), s.get("coverage_95_position"))
            rows.append((log, name, s["runtime_s"], s["real_time_factor"], wall, *score))
    print(f"\nsimulate {a.duration:g} s with raw measurements: {t_sim:.1f} s wall")
    print(f"{'log':18} {'filter':12} {'filter [s]':>10} {'real time':>10} {'command [s]':>12}"
          f" {'RMSE [m]':>9} {'coverage':>9}")  # fmt: skip
    for log, name, rt, rtf, wall, rmse, cov in rows:
        print(f"{log:18} {name:12} {rt:10.2f} {rtf:9.0f}x {wall:12.1f} {rmse:9.3f} {cov:9.3f}")
    print(f"\nfolders under {work}")


if __name__ == "__main__":
    main()
